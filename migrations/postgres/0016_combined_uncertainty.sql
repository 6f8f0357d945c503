-- rrlab schema, part 16: the steady coefficient's combined standard uncertainty. PostgreSQL
-- version (types: see 0001).
--
-- A fit on a rig whose calibration values carry standard uncertainties has a GUM budget
-- (`standards.uncertainty_budget` in `fit_detail`); its combined standard uncertainty u_c is
-- kept beside the fit's own standard error so that a history can weight its runs by either
-- without reading the report. Null without a budget. Fits stored before this part have it
-- filled from their budget.
alter table fit add column cr_steady_uc double precision;

update fit set cr_steady_uc = cast(d.standards::jsonb #>> '{uncertainty_budget,combined}' as double precision)
  from fit_detail d
 where d.fit_id = fit.fit_id and d.standards is not null
   and d.standards::jsonb #>> '{uncertainty_budget,combined}' is not null;
