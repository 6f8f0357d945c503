-- rrlab schema, part 8: an Idempotency-Key claim is a lease. PostgreSQL version (types: see 0001).

-- The request that holds a claim renews `lease_until` while it runs. A claim with no answer
-- whose lease has run out (its request ended without one: client gone, panic, SIGKILL) may be
-- taken over by a retry, which then runs the request afresh. `holder` names the request that
-- holds the claim: work commits together with its answer only while that request still holds
-- it, so two holders can never both store the work.
--
-- `answer_final` is 0 for an answer written with the first part of the work while the rest
-- still runs (an upload's stored trace, before its default fit): a retry replays it once the
-- lease has run out, and waits for the final answer while it has not. An integer 0/1, as in
-- SQLite, so the same `i64` reads work on both backends.
alter table idempotency add column holder text;
alter table idempotency add column lease_until timestamptz;
alter table idempotency add column answer_final bigint not null default 1;
