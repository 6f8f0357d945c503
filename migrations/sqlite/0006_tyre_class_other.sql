-- no-transaction
-- Tyres outside C1–C3 (bicycle, motorcycle, aircraft, …) are registered with class 'other':
-- they get fits and histories but no EU label class. SQLite cannot change a CHECK constraint
-- in place, so the table is rebuilt (the documented procedure: foreign keys off, copy, swap,
-- check, on again). Its columns, order and contents are unchanged; the tables that refer to
-- tyre keep referring to it by name.
PRAGMA foreign_keys = OFF;
BEGIN;
create table tyre_rebuilt (
    tyre_id      text primary key not null,
    designation  text,
    class        text not null check (class in ('C1', 'C2', 'C3', 'other')),
    load_index   integer check (load_index between 1 and 279),
    manufacturer text,
    model        text,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    created_by   text
) strict;
insert into tyre_rebuilt (tyre_id, designation, class, load_index, manufacturer, model, created_at, created_by)
    select tyre_id, designation, class, load_index, manufacturer, model, created_at, created_by from tyre;
drop table tyre;
alter table tyre_rebuilt rename to tyre;
COMMIT;
PRAGMA foreign_keys = ON;
