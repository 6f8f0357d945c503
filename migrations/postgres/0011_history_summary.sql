-- rrlab schema, part 11: a tyre's history summary, kept up to date by the writes that change it.
-- PostgreSQL version (types: see 0001).
--
-- A tyre's summary (per method and coefficient: runs, Σw, Σwx, Σx, Σx² in N/kN, the rigs, the
-- repeated runs left out) counts each run once, by its newest live fit with a steady value, and
-- each external result. Computing it from the fits is two passes over the tyre's fits per
-- request (100 ms at 50,000 fits); these tables hold it instead, changed in the transaction of
-- every write that changes it: a fit stored or deleted, a trace deleted, a result stored.
-- A history filtered by time, load or pressure still reads the fits.
--
-- `history_run`: one row per run set of a tyre and model (`run_key`: the fit's `content_key`,
-- or its `trace_key` where that is null), with the newest fit that counts and how many distinct
-- trace sets its fits used (all but one are repeats of the same content). Each run set is kept
-- twice: over all rigs (`scope` ''), as the unfiltered history counts it, and over its rig alone
-- (`scope` the rig), as a history filtered by that rig counts it (the same file run on two rigs
-- is one run set overall, and one on each rig). A row without a
-- newest fit counts nothing: it is there for a moment, as the lock of a run set being counted.
create table history_run (
    tyre_id       text not null references tyre (tyre_id),
    model         text not null,
    scope         text not null,
    run_key       text not null,
    newest_fit_id bigint references fit (fit_id),
    trace_keys    bigint not null,
    primary key (tyre_id, model, scope, run_key)
);

-- `history_sum`: the sums per tyre, method, source, coefficient, scope (as above) and rig
-- (`rig_id` is '' for external results, which are in scope '' only), with x = 1000·Cr and
-- s = 1000·SE (N/kN) and w = 1/s².
create table history_sum (
    tyre_id     text not null references tyre (tyre_id),
    method      text not null,
    external    bigint not null check (external in (0, 1)),
    coefficient text not null,
    scope       text not null,
    rig_id      text not null,
    n           bigint not null,
    sum_w       double precision not null,
    sum_wx      double precision not null,
    sum_x       double precision not null,
    sum_xx      double precision not null,
    repeats     bigint not null,
    primary key (tyre_id, method, external, coefficient, scope, rig_id)
);

-- `history_count`: the entries of a tyre's history (its live fits and its results) per method
-- and rig ('' for results), for the history's `total`.
create table history_count (
    tyre_id text not null references tyre (tyre_id),
    method  text not null,
    rig_id  text not null,
    entries bigint not null,
    primary key (tyre_id, method, rig_id)
);

-- Filled from what is stored, with the definitions the server keeps them by.
insert into history_run (tyre_id, model, scope, run_key, newest_fit_id, trace_keys)
select tyre_id, model, '', coalesce(content_key, trace_key), max(fit_id), count(distinct trace_key)
  from fit f
 where deleted_at is null and cr_steady is not null and cr_steady_se > 0
   and not exists (select 1 from fit_trace ft join trace t on t.trace_id = ft.trace_id
                    where ft.fit_id = f.fit_id and t.deleted_at is not null)
 group by tyre_id, model, coalesce(content_key, trace_key);

insert into history_run (tyre_id, model, scope, run_key, newest_fit_id, trace_keys)
select tyre_id, model, rig_id, coalesce(content_key, trace_key), max(fit_id),
       count(distinct trace_key)
  from fit f
 where deleted_at is null and cr_steady is not null and cr_steady_se > 0
   and not exists (select 1 from fit_trace ft join trace t on t.trace_id = ft.trace_id
                    where ft.fit_id = f.fit_id and t.deleted_at is not null)
 group by tyre_id, model, rig_id, coalesce(content_key, trace_key);

insert into history_sum (tyre_id, method, external, coefficient, scope, rig_id, n, sum_w, sum_wx,
                         sum_x, sum_xx, repeats)
select f.tyre_id, f.model, 0, f.steady_name, r.scope, f.rig_id, count(*),
       sum(1.0 / ((1000.0 * f.cr_steady_se) * (1000.0 * f.cr_steady_se))),
       sum((1000.0 * f.cr_steady) / ((1000.0 * f.cr_steady_se) * (1000.0 * f.cr_steady_se))),
       sum(1000.0 * f.cr_steady), sum((1000.0 * f.cr_steady) * (1000.0 * f.cr_steady)),
       sum(r.trace_keys - 1)
  from history_run r join fit f on f.fit_id = r.newest_fit_id
 group by f.tyre_id, f.model, f.steady_name, r.scope, f.rig_id;

insert into history_sum (tyre_id, method, external, coefficient, scope, rig_id, n, sum_w, sum_wx,
                         sum_x, sum_xx, repeats)
select tyre_id, method, 1, 'cr', '', '', count(*),
       sum(1.0 / ((1000.0 * cr_se) * (1000.0 * cr_se))),
       sum((1000.0 * cr) / ((1000.0 * cr_se) * (1000.0 * cr_se))),
       sum(1000.0 * cr), sum((1000.0 * cr) * (1000.0 * cr)), 0
  from result
 group by tyre_id, method;

insert into history_count (tyre_id, method, rig_id, entries)
select tyre_id, model, rig_id, count(*)
  from fit f
 where deleted_at is null
   and not exists (select 1 from fit_trace ft join trace t on t.trace_id = ft.trace_id
                    where ft.fit_id = f.fit_id and t.deleted_at is not null)
 group by tyre_id, model, rig_id;

insert into history_count (tyre_id, method, rig_id, entries)
select tyre_id, method, '', count(*) from result group by tyre_id, method;
