-- rrlab schema, part 9: blobs by content address. PostgreSQL version (types: see 0001).

-- The raw bytes of an upload and its parsed samples are each stored once, under the SHA-256 of
-- their bytes, in the blob store: this table (the default), a directory, or an S3 bucket. A
-- blob is written and made durable before the record that refers to it commits, so a record
-- never points at a missing blob; a blob that no record refers to (its upload failed after the
-- blob was written) is removed by the sweeper once it is older than any request can run.
--
-- Every blob has a row here, whichever store holds its bytes: `bytes` is the blob itself when the
-- store is this database, and null when it is a directory or a bucket (the row is then the
-- index of what the store must hold, which the sweeper and `migrate-to` read). `created_at` is
-- refreshed when the same content is written again, so that the sweeper, which only removes
-- blobs older than any request can run, cannot remove one that an upload is about to refer to.
create table blob (
    sha256     text primary key,
    size       bigint not null,
    created_at timestamptz not null default now(),
    bytes      bytea,
    sweeping_at timestamptz
);

-- The address of a trace's samples (`raw_sha256` is the raw bytes' address already). Null for a
-- trace stored before this version until the server moves its bytes out of `trace_raw` and
-- `trace_samples` into the blob store at start (those tables then stay empty).
alter table trace add column samples_sha256 text;
alter table trace add column samples_encoding text not null default 'f64le-time-then-signal';

-- `sweeping_at` is set by the sweeper when it claims a blob of a directory or a bucket to remove
-- it (object first, then the row); an upload of the same content waits for the removal to end.
-- The sweeper finds the blobs no trace refers to through these indexes.
create index trace_by_raw_blob on trace (raw_sha256);
create index trace_by_samples_blob on trace (samples_sha256);
