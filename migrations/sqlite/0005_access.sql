-- rrlab schema, part 5: access control, idempotent retries and the audit trail.

-- An API token. Only the SHA-256 of the token is stored: a token carries 256 random bits, so
-- a fast hash is as strong as a slow one here, and lookups stay cheap on every request.
create table token (
    token_id     integer primary key autoincrement,
    name         text not null,
    role         text not null check (role in ('reader', 'technician', 'admin')),
    token_hash   text not null unique,
    created_by   text not null,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    last_used_at text,
    revoked_at   text
) strict;

-- A browser session after sign-in. The cookie carries a random id whose hash is stored here;
-- `csrf` is the per-session value every form post must echo.
create table session (
    session_hash text primary key not null,
    token_id     integer not null references token (token_id),
    csrf         text not null,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    expires_at   text not null
) strict;

-- A claimed Idempotency-Key: the first request with a key stores its answer here; a retry
-- with the same key and body gets the same answer. `status` is null while the first request
-- is still running.
create table idempotency (
    scope        text primary key not null,   -- token id, route and the client's key
    request_hash text not null,
    status       integer,
    content_type text,
    location     text,
    body         blob,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
) strict;

-- Who made what (the token's name), and soft deletion.
alter table tyre  add column created_by text;
alter table rig   add column created_by text;
alter table trace add column created_by text;
alter table fit   add column created_by text;
alter table trace add column deleted_at text;
alter table trace add column deleted_by text;
alter table fit   add column deleted_at text;
alter table fit   add column deleted_by text;
