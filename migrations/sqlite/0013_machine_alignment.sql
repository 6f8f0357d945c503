-- rrlab schema, part 13: machine alignment (ISO 28580 as applied by Regulation (EU) 2020/740).
--
-- A machine is a rig (one spindle, one method). Each alignment campaign is kept: the tyres
-- with the machine's repeated values and the reference laboratory's, the network coefficients
-- A1, B1 (JSON `campaign`), the fitted line and its checks (JSON `fit`), when it was measured and
-- until when it is valid (two years). Append-only: a fit uses the newest campaign valid at its
-- measurement time, unless a machine change was recorded after that campaign.
create table machine_alignment (
    alignment_id integer primary key autoincrement,
    rig_id       text not null references rig (rig_id),
    tyre_class   text not null check (tyre_class in ('C1', 'C2', 'C3')),
    campaign     text not null check (json_valid(campaign)),
    fit          text not null check (json_valid(fit)),
    measured_at  text not null,
    valid_until  text not null,
    created_at   text not null,
    created_by   text
) strict;

create index machine_alignment_by_rig on machine_alignment (rig_id, measured_at);

-- A recorded change of a machine (a new drum surface, a rebuilt spindle, a new load cell): every
-- alignment measured before it stops applying from then on.
create table machine_change (
    change_id  integer primary key autoincrement,
    rig_id     text not null references rig (rig_id),
    changed_at text not null,
    note       text not null,
    created_at text not null,
    created_by text
) strict;

create index machine_change_by_rig on machine_change (rig_id, changed_at);
