-- rrlab schema, part 7: a fit's runs by content.

-- The sorted SHA-256 of the raw bytes of the traces a fit used, `ab12…,cd34…`. The same file
-- uploaded twice is two traces with one content: a tyre's summary counts such a set of runs
-- once (its newest fit), and its history marks the duplicate. Computed from `fit_trace` and
-- `trace` when the fit is stored; filled here for the fits stored before.
alter table fit add column content_key text;

update fit set content_key = (
    select group_concat(t.raw_sha256, ',' order by t.raw_sha256)
      from fit_trace ft join trace t using (trace_id)
     where ft.fit_id = fit.fit_id);

create index fit_by_content on fit (tyre_id, model, content_key, fit_id);
