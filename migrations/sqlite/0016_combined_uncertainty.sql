-- rrlab schema, part 16: the steady coefficient's combined standard uncertainty.
--
-- A fit on a rig whose calibration values carry standard uncertainties has a GUM budget
-- (`standards.uncertainty_budget` in `fit_detail`); its combined standard uncertainty u_c is
-- kept beside the fit's own standard error so that a history can weight its runs by either
-- without reading the report. Null without a budget. Fits stored before this part have it
-- filled from their budget.
alter table fit add column cr_steady_uc real;

update fit set cr_steady_uc = (
    select json_extract(d.standards, '$.uncertainty_budget.combined')
      from fit_detail d where d.fit_id = fit.fit_id)
 where exists (select 1 from fit_detail d where d.fit_id = fit.fit_id
                 and json_extract(d.standards, '$.uncertainty_budget.combined') is not null);
