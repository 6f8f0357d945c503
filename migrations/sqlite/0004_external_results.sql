-- rrlab schema, part 4: results measured elsewhere.

-- A rolling-resistance value posted by another system (e.g. a drum machine's own ISO 28580
-- value). It joins the tyre's history and comparisons, always marked external.
create table result (
    result_id     integer primary key autoincrement,
    tyre_id       text not null references tyre (tyre_id),
    method        text not null check (method in ('pendulum', 'drum_coastdown', 'vehicle_coastdown', 'other')),
    cr            real not null,
    cr_se         real not null check (cr_se > 0),
    load_n        real,
    pressure_kpa  real,
    ambient_c     real,
    speed_kmh     real,
    source_system text not null,
    trace_id      integer references trace (trace_id),
    measured_at   text not null,
    notes         text,
    created_at    text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

create index result_by_tyre on result (tyre_id, measured_at, result_id);
