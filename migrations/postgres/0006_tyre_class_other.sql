-- rrlab schema, part 6: tyres outside C1–C3 (bicycle, motorcycle, aircraft, …) are registered
-- with class 'other': they get fits and histories but no EU label class. PostgreSQL version.
-- SQLite rebuilds the table to change its CHECK constraint; PostgreSQL changes the constraint
-- in place (the name is the one PostgreSQL gave the column check in 0001). The columns, their
-- order, the contents and the references to tyre are unchanged.
alter table tyre
    drop constraint tyre_class_check,
    add constraint tyre_class_check check (class in ('C1', 'C2', 'C3', 'other'));
