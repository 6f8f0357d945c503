-- rrlab schema, part 10: fits as jobs on a lease queue.

-- Every fit runs as a job, so that any instance's workers can take it. A worker claims the
-- oldest queued job (or a running one whose lease ran out: its instance died) by setting
-- `holder` and `lease_until`, renews the lease while it works, and stores the result together
-- with `state = 'done'` only while it still holds the lease. A synchronous fit request waits
-- for its job; a batch (several fits) is answered 202 with the job's URL and polled.
--
-- `request` is the job's input as JSON: the fit requests, in order. `done`/`total` count them for
-- its progress; each one's outcome is a row of `fit_job_item`, written in the same transaction
-- as its fit (and only while the worker holds the lease), so a job taken over after its
-- worker died goes on from the first fit not done and never makes one twice. `result` is the
-- job's own problem when it failed as a whole.
create table fit_job (
    job_id       integer primary key,
    kind         text not null check (kind in ('fit', 'batch')),
    request      text not null,
    state        text not null default 'queued'
                 check (state in ('queued', 'running', 'done', 'failed')),
    holder       text,
    lease_until  text,
    attempts     integer not null default 0,
    total        integer not null default 1,
    done         integer not null default 0,
    result       text,
    created_by   text not null,
    created_at   text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    started_at   text,
    finished_at  text
) strict;

create index fit_job_waiting on fit_job (state, job_id);

-- One outcome per fit request of a job: the fit made, or the problem that refused it (JSON).
create table fit_job_item (
    job_id    integer not null references fit_job (job_id),
    position  integer not null,
    fit_id    integer references fit (fit_id),
    problem   text,
    primary key (job_id, position),
    check ((fit_id is null) != (problem is null))
) strict;
