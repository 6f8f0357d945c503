-- rrlab schema, part 1: the register (tyres, rigs) and uploaded traces.
-- Append-only: later changes go in new files. Times are UTC RFC 3339 text with milliseconds,
-- which sort correctly as text.

-- A tyre under test, named by the lab (a serial, or a specification code).
create table tyre (
    tyre_id      text primary key not null,
    designation  text,
    class        text not null check (class in ('C1', 'C2', 'C3')),
    load_index   integer check (load_index between 1 and 279),
    manufacturer text,
    model        text,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

-- A calibrated test machine. `calibration` holds the kind's values as JSON (DESIGN.md §2),
-- validated by the server before they are written.
create table rig (
    rig_id      text primary key not null,
    kind        text not null check (kind in ('pendulum', 'drum', 'vehicle')),
    name        text,
    calibration text not null check (json_valid(calibration)),
    created_at  text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

-- One run as uploaded: conditions and a summary of the parsed columns. The bytes and the
-- samples live in their own tables so listing traces never reads megabytes.
create table trace (
    trace_id              integer primary key autoincrement,
    kind                  text not null check (kind in ('pendulum', 'coastdown')),
    tyre_id               text not null references tyre (tyre_id),
    rig_id                text not null references rig (rig_id),
    load_n                real,
    pressure_kpa          real,
    ambient_c             real,
    contact_patch_m       real,
    tyre_inertia_kg_m2    real,
    tyre_rolling_radius_m real,
    t_since_warmup_s      real,
    direction             text,
    operator              text,
    notes                 text,
    -- how it arrived: 'csv', 'multipart' or 'json', its media type and file name if any
    upload_format         text not null check (upload_format in ('csv', 'multipart', 'json')),
    content_type          text not null,
    file_name             text,
    -- the columns as uploaded (headers, units, ignored columns) as JSON
    source_columns        text not null check (json_valid(source_columns)),
    sample_count          integer not null check (sample_count > 0),
    t_start_s             real not null,
    duration_s            real not null,
    sample_rate_hz        real not null,
    raw_sha256            text not null,
    raw_bytes             integer not null,
    uploaded_at           text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

create index trace_by_tyre on trace (tyre_id, trace_id);
create index trace_by_kind on trace (kind, trace_id);

-- The upload's bytes exactly as received.
create table trace_raw (
    trace_id integer primary key references trace (trace_id),
    bytes    blob not null
) strict;

-- The parsed samples in SI: little-endian f64, all times then all signal values
-- (angle in rad, or surface speed in m/s).
create table trace_samples (
    trace_id integer primary key references trace (trace_id),
    encoding text not null default 'f64le-time-then-signal',
    samples  blob not null
) strict;
