-- rrlab schema, part 7: a fit's runs by content. PostgreSQL version (types: see 0001).

-- The sorted SHA-256 of the raw bytes of the traces a fit used, `ab12…,cd34…`. The same file
-- uploaded twice is two traces with one content: a tyre's summary counts such a set of runs
-- once (its newest fit), and its history marks the duplicate. Computed from `fit_trace` and
-- `trace` when the fit is stored; filled here for the fits stored before (null for a fit with
-- no traces, as SQLite's group_concat gives).
alter table fit add column content_key text;

update fit set content_key = (
    select string_agg(t.raw_sha256, ',' order by t.raw_sha256)
      from fit_trace ft join trace t using (trace_id)
     where ft.fit_id = fit.fit_id);

create index fit_by_content on fit (tyre_id, model, content_key, fit_id);
