-- rrlab schema, part 2: fits.

-- One estimation over one or more traces: its headline values, small enough that a tyre's
-- history scans thousands of fits quickly. The full report lives in `fit_detail`.
create table fit (
    fit_id         integer primary key autoincrement,
    model          text not null check (model in ('pendulum', 'drum_coastdown', 'vehicle_coastdown')),
    model_version  text not null,
    tyre_id        text not null references tyre (tyre_id),
    rig_id         text not null references rig (rig_id),
    -- the traces as a sorted list `1,4,7`: fits of the same runs share it, so a summary
    -- counts each set of runs once (its newest fit)
    trace_key      text not null,
    -- test conditions of the first trace, for filtering a tyre's history
    load_n         real,
    pressure_kpa   real,
    ambient_c      real,
    -- when the runs were made: the upload time of the newest trace
    measured_at    text not null,
    -- the headline steady-state coefficient: which parameter, its value, SE and 95 % interval
    steady_name    text,
    cr_steady      real,
    cr_steady_se   real,
    cr_steady_lo   real,
    cr_steady_hi   real,
    -- the transient term (pendulum cr2, drum d), same layout
    transient_name text,
    transient      real,
    transient_se   real,
    transient_lo   real,
    transient_hi   real,
    -- warning codes and messages, as JSON, so a history needs no report parsing
    warnings       text not null check (json_valid(warnings)),
    created_at     text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

create index fit_by_tyre on fit (tyre_id, measured_at, fit_id);
-- a tyre's runs, for the newest fit of each set of runs
create index fit_by_run on fit (tyre_id, model, trace_key, fit_id);

-- The full result of a fit, as JSON: options with defaults filled in, the rig's calibration
-- as it was when the fit ran (recalibrating a rig never rewrites history), the report
-- (parameters, covariance, diagnostics, warnings, per-swing or per-run details) and the
-- steady-state value against the standards. Kept apart from `fit` because it is large.
create table fit_detail (
    fit_id       integer primary key references fit (fit_id),
    options      text not null check (json_valid(options)),
    rig_snapshot text not null check (json_valid(rig_snapshot)),
    report       text not null check (json_valid(report)),
    standards    text check (standards is null or json_valid(standards))
) strict;

-- Which traces a fit used, in the order given.
create table fit_trace (
    fit_id   integer not null references fit (fit_id),
    trace_id integer not null references trace (trace_id),
    position integer not null,
    primary key (fit_id, position)
) strict;

create index fit_trace_by_trace on fit_trace (trace_id);
