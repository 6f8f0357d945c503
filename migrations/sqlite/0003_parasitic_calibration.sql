-- rrlab schema, part 3: parasitic-loss calibrations of drum rigs (DESIGN.md §4.1).

-- A skim-run (or tyre-lifted) fit of a drum rig's parasitic losses p0 + p1 v + p2 v² with
-- their covariance, as JSON. Append-only: the newest row of a rig is its current
-- calibration; fits copy the one they used into their own options, so a recalibration never
-- rewrites history.
create table rig_parasitic (
    rig_parasitic_id integer primary key autoincrement,
    rig_id           text not null references rig (rig_id),
    calibration      text not null check (json_valid(calibration)),
    report           text not null check (json_valid(report)),
    trace_ids        text not null check (json_valid(trace_ids)),
    created_at       text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

create index rig_parasitic_by_rig on rig_parasitic (rig_id, rig_parasitic_id);
