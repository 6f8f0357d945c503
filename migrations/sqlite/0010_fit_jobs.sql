-- rrlab schema, part 10: fits as jobs on a lease queue.

-- A batch of fits (kind `batch`: a list of fit requests, or every trace of a tyre) is a job
-- that any instance's workers can take; it is answered 202 with the job's URL and polled. A
-- single fit request is answered by the instance that received it (kind `fit` is kept for
-- queuing those too). A worker claims the oldest queued job (or a running one whose lease ran
-- out: its instance died) by setting `holder` and `lease_until`, and renews the lease while it
-- works.
--
-- `request` is the job's input as JSON: the fit requests, in order. `done`/`total` count them for
-- its progress; each one's outcome is a row of `fit_job_item`, written in the same transaction
-- as its fit (and only while the worker holds the lease), so a job taken over after its
-- worker died goes on from the first fit not done and never makes one twice. `stalls` counts
-- the claims in a row that found `done` where the last claim left it (`claimed_done`): a fit
-- request that keeps stopping its worker (a crash) is given up on the third such claim (after two runs that
-- stopped their worker), with a problem as its outcome, so that one bad request cannot stop the job or every instance in turn. `result` is the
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
    claimed_done integer,
    stalls       integer not null default 0,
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
