-- rrlab schema, part 12: DAQ files (MDF4, TDMS, VBO, mark logs) and per-rig channel maps.
--
-- `file_format` says what the stored bytes are ('csv', 'json', 'mdf4', 'tdms', 'vbo');
-- `upload_format` keeps saying how they arrived ('csv': the file as the request body with the
-- metadata in the query, whatever the file is; 'multipart'; 'json'). Earlier rows were CSV or
-- JSON, as their upload format says.
alter table trace add column file_format text not null default 'csv'
    check (file_format in ('csv', 'json', 'mdf4', 'tdms', 'vbo'));
update trace set file_format = 'json' where upload_format = 'json';

-- A run cut from a session recording (several coast-downs in one file): the session's own
-- trace, and the run's window in the session's seconds. The run's raw bytes are the session
-- file's (one blob, by content address); its samples are the window's.
alter table trace add column source_trace_id integer references trace (trace_id);
alter table trace add column source_t0_s real;
alter table trace add column source_t1_s real;

-- Which channels of a rig's DAQ files are time, signal and marks (JSON, docs/formats.md).
-- Append-only and numbered per rig: the highest version is current, and a trace's summary
-- names the version it was read with, so a changed map never reinterprets a stored trace.
create table rig_channel_map (
    rig_id      text not null references rig (rig_id),
    version     integer not null check (version > 0),
    map         text not null check (json_valid(map)),
    created_at  text not null,
    created_by  text,
    primary key (rig_id, version)
) strict;
