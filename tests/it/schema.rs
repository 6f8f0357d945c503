//! The PostgreSQL migrations (`migrations/postgres`) against the SQLite ones
//! (`migrations/sqlite`): the same versions, and at every version the same tables, columns,
//! keys, checks and indexes (docs/storage.md).
//!
//! Each side is read into one description ([`Schema`]) in common terms, SQLite through its
//! pragmas and `sqlite_master`, PostgreSQL through `information_schema` and `pg_catalog`, and
//! [`differences`] lists every mismatch by table and column. The type mapping:
//!
//! | SQLite (strict) | PostgreSQL | [`Kind`] |
//! |---|---|---|
//! | `integer` | `bigint` (`integer`, `smallint` also match) | `Integer` |
//! | `real` | `double precision` | `Real` |
//! | `text`, name ending `_at` or `_until` | `timestamptz` | `Timestamp` |
//! | any other `text` | `text` | `Text` |
//! | `blob` | `bytea` | `Bytes` |
//!
//! A rowid id (a lone `integer primary key` that is not also a foreign key) must be an identity
//! column; a primary-key column counts as not null on both sides (PostgreSQL implies it, SQLite
//! enforces it for rowid ids and in strict tables). A check is compared by the columns it reads.
//!
//! The tests that need PostgreSQL skip without `RRLAB_TEST_POSTGRES_URL` (see
//! `harness::postgres`); the others need nothing.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::Path;

use sqlx::Row;
use sqlx::migrate::Migrator;
use sqlx::postgres::PgPool;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePool, SqlitePoolOptions};

use crate::harness::postgres;

const SQLITE_MIGRATIONS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/migrations/sqlite");
const POSTGRES_MIGRATIONS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/migrations/postgres");

/// A column's type in common terms.
#[derive(Clone, Debug, PartialEq, Eq)]
enum Kind {
    Integer,
    Real,
    Text,
    Timestamp,
    Bytes,
    /// A type outside the mapping, as the database names it: never matches the other side.
    Other(String),
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct Column {
    name: String,
    kind: Kind,
    not_null: bool,
    has_default: bool,
    /// A rowid id in SQLite, an identity column in PostgreSQL.
    generated: bool,
}

#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
struct ForeignKey {
    columns: Vec<String>,
    table: String,
    references: Vec<String>,
}

impl fmt::Display for ForeignKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "({}) → {}.({})",
            self.columns.join(", "),
            self.table,
            self.references.join(", ")
        )
    }
}

#[derive(Clone, Debug, PartialEq, Eq)]
struct Index {
    unique: bool,
    columns: Vec<String>,
}

/// One table, in the terms both databases share.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
struct Table {
    /// In order.
    columns: Vec<Column>,
    /// In key order.
    primary_key: Vec<String>,
    foreign_keys: BTreeSet<ForeignKey>,
    /// The column lists of `unique` constraints (the primary key aside).
    unique: BTreeSet<Vec<String>>,
    /// The indexes made by `create index`, by name.
    indexes: BTreeMap<String, Index>,
    /// For each check constraint, the sorted columns it reads; sorted.
    checks: Vec<Vec<String>>,
}

/// Every table but `_sqlx_migrations`, by name.
type Schema = BTreeMap<String, Table>;

/// Every mismatch between the two descriptions, one line each, naming the table and (where
/// there is one) the column. Empty when they agree.
fn differences(sqlite: &Schema, postgres: &Schema) -> Vec<String> {
    let mut found = Vec::new();
    for name in sqlite.keys().filter(|t| !postgres.contains_key(*t)) {
        found.push(format!("table {name}: only in sqlite"));
    }
    for name in postgres.keys().filter(|t| !sqlite.contains_key(*t)) {
        found.push(format!("table {name}: only in postgres"));
    }
    for (name, s) in sqlite {
        if let Some(p) = postgres.get(name) {
            table_differences(name, s, p, &mut found);
        }
    }
    found
}

fn table_differences(table: &str, s: &Table, p: &Table, found: &mut Vec<String>) {
    let names = |t: &Table| t.columns.iter().map(|c| c.name.clone()).collect::<Vec<_>>();
    let (s_names, p_names) = (names(s), names(p));
    for column in s_names.iter().filter(|c| !p_names.contains(c)) {
        found.push(format!("table {table}, column {column}: only in sqlite"));
    }
    for column in p_names.iter().filter(|c| !s_names.contains(c)) {
        found.push(format!("table {table}, column {column}: only in postgres"));
    }
    let common = |from: &[String], other: &[String]| {
        from.iter()
            .filter(|c| other.contains(c))
            .cloned()
            .collect::<Vec<_>>()
    };
    if common(&s_names, &p_names) != common(&p_names, &s_names) {
        found.push(format!(
            "table {table}: columns in another order: sqlite ({}), postgres ({})",
            s_names.join(", "),
            p_names.join(", ")
        ));
    }
    for sc in &s.columns {
        let Some(pc) = p.columns.iter().find(|c| c.name == sc.name) else {
            continue;
        };
        let column = &sc.name;
        let mut differ = |what: &str, s_value: String, p_value: String| {
            if s_value != p_value {
                found.push(format!(
                    "table {table}, column {column}: {what} is {s_value} in sqlite, {p_value} in postgres"
                ));
            }
        };
        differ(
            "the type",
            format!("{:?}", sc.kind),
            format!("{:?}", pc.kind),
        );
        differ("not null", sc.not_null.to_string(), pc.not_null.to_string());
        differ(
            "has a default",
            sc.has_default.to_string(),
            pc.has_default.to_string(),
        );
        differ(
            "generated (rowid id / identity)",
            sc.generated.to_string(),
            pc.generated.to_string(),
        );
    }
    if s.primary_key != p.primary_key {
        found.push(format!(
            "table {table}, column {}: primary key ({}) in sqlite, ({}) in postgres",
            first_of(&s.primary_key, &p.primary_key),
            s.primary_key.join(", "),
            p.primary_key.join(", ")
        ));
    }
    for (side, fks, other) in [
        ("sqlite", &s.foreign_keys, &p.foreign_keys),
        ("postgres", &p.foreign_keys, &s.foreign_keys),
    ] {
        for fk in fks.difference(other) {
            found.push(format!(
                "table {table}, column {}: foreign key {fk} only in {side}",
                fk.columns.join(", ")
            ));
        }
    }
    for (side, unique, other) in [
        ("sqlite", &s.unique, &p.unique),
        ("postgres", &p.unique, &s.unique),
    ] {
        for columns in unique.difference(other) {
            found.push(format!(
                "table {table}, column {}: unique ({}) only in {side}",
                columns.join(", "),
                columns.join(", ")
            ));
        }
    }
    for (side, indexes, other) in [
        ("sqlite", &s.indexes, &p.indexes),
        ("postgres", &p.indexes, &s.indexes),
    ] {
        for (name, index) in indexes.iter().filter(|(n, _)| !other.contains_key(*n)) {
            found.push(format!(
                "table {table}, index {name} ({}): only in {side}",
                index.columns.join(", ")
            ));
        }
    }
    for (name, si) in &s.indexes {
        if let Some(pi) = p.indexes.get(name)
            && si != pi
        {
            found.push(format!(
                "table {table}, index {name}, column {}: {}({}) in sqlite, {}({}) in postgres",
                first_of(&si.columns, &pi.columns),
                if si.unique { "unique " } else { "" },
                si.columns.join(", "),
                if pi.unique { "unique " } else { "" },
                pi.columns.join(", ")
            ));
        }
    }
    if s.checks != p.checks {
        let show = |checks: &[Vec<String>]| {
            checks
                .iter()
                .map(|c| format!("check({})", c.join(", ")))
                .collect::<Vec<_>>()
                .join(" ")
        };
        let mut changed: Vec<String> = s
            .checks
            .iter()
            .chain(&p.checks)
            .filter(|c| {
                let count = |list: &[Vec<String>]| list.iter().filter(|x| x == c).count();
                count(&s.checks) != count(&p.checks)
            })
            .flatten()
            .cloned()
            .collect();
        changed.dedup();
        found.push(format!(
            "table {table}, column {}: checks differ: sqlite {}, postgres {}",
            changed.join(", "),
            show(&s.checks),
            show(&p.checks)
        ));
    }
}

/// The first column where two lists differ (or the first of either), for a message.
fn first_of(a: &[String], b: &[String]) -> String {
    a.iter()
        .zip(b)
        .find(|(x, y)| x != y)
        .map(|(x, _)| x.clone())
        .or_else(|| a.get(b.len()).or(b.get(a.len())).cloned())
        .unwrap_or_default()
}

/// The SQLite type mapping, with the rule for times: a `text` column whose name ends `_at` or
/// `_until` holds an RFC 3339 time.
fn sqlite_kind(declared: &str, column: &str) -> Kind {
    match declared.to_ascii_lowercase().as_str() {
        "integer" => Kind::Integer,
        "real" => Kind::Real,
        "text" if column.ends_with("_at") || column.ends_with("_until") => Kind::Timestamp,
        "text" => Kind::Text,
        "blob" => Kind::Bytes,
        other => Kind::Other(format!("sqlite {other}")),
    }
}

fn postgres_kind(data_type: &str) -> Kind {
    match data_type {
        "bigint" | "integer" | "smallint" => Kind::Integer,
        "double precision" => Kind::Real,
        "text" => Kind::Text,
        "timestamp with time zone" => Kind::Timestamp,
        "bytea" => Kind::Bytes,
        other => Kind::Other(format!("postgres {other}")),
    }
}

async fn describe_sqlite(pool: &SqlitePool) -> Schema {
    let tables = sqlx::query(
        "select name, sql from sqlite_master
          where type = 'table' and name not like 'sqlite_%' and name <> '_sqlx_migrations'",
    )
    .fetch_all(pool)
    .await
    .expect("sqlite: the tables");
    let mut schema = Schema::new();
    for row in tables {
        let name: String = row.get("name");
        let sql: String = row.get("sql");
        let mut table = Table::default();

        let columns = sqlx::query(
            r#"select name, type, "notnull", dflt_value, pk from pragma_table_info(?) order by cid"#,
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("sqlite: table_info");
        let mut key: Vec<(i64, String)> = Vec::new();
        for c in &columns {
            let column: String = c.get("name");
            let pk: i64 = c.get("pk");
            if pk > 0 {
                key.push((pk, column.clone()));
            }
            table.columns.push(Column {
                kind: sqlite_kind(&c.get::<String, _>("type"), &column),
                not_null: c.get::<i64, _>("notnull") == 1 || pk > 0,
                has_default: c.get::<Option<String>, _>("dflt_value").is_some(),
                generated: false,
                name: column,
            });
        }
        key.sort();
        table.primary_key = key.into_iter().map(|(_, c)| c).collect();

        let fks = sqlx::query(
            r#"select id, "table", "from", "to" from pragma_foreign_key_list(?) order by id, seq"#,
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("sqlite: foreign_key_list");
        let mut by_id: BTreeMap<i64, ForeignKey> = BTreeMap::new();
        for fk in fks {
            let entry = by_id.entry(fk.get("id")).or_insert_with(|| ForeignKey {
                columns: vec![],
                table: fk.get("table"),
                references: vec![],
            });
            entry.columns.push(fk.get("from"));
            entry.references.push(
                fk.get::<Option<String>, _>("to")
                    .unwrap_or_else(|| "(its primary key)".into()),
            );
        }
        table.foreign_keys = by_id.into_values().collect();

        // A rowid id: the lone `integer primary key`, generated when not given, unless the
        // value is another table's id (then it is always given).
        if let [only] = table.primary_key.as_slice() {
            let in_fk = table
                .foreign_keys
                .iter()
                .any(|fk| fk.columns == [only.clone()]);
            if let Some(column) = table.columns.iter_mut().find(|c| &c.name == only)
                && column.kind == Kind::Integer
                && !in_fk
            {
                column.generated = true;
            }
        }

        let indexes = sqlx::query(r#"select name, "unique", origin from pragma_index_list(?)"#)
            .bind(&name)
            .fetch_all(pool)
            .await
            .expect("sqlite: index_list");
        for index in indexes {
            let index_name: String = index.get("name");
            let columns: Vec<String> =
                sqlx::query_scalar("select name from pragma_index_info(?) order by seqno")
                    .bind(&index_name)
                    .fetch_all(pool)
                    .await
                    .expect("sqlite: index_info");
            match index.get::<String, _>("origin").as_str() {
                "pk" => {}
                "u" => {
                    table.unique.insert(columns);
                }
                _ => {
                    let unique = index.get::<i64, _>("unique") == 1;
                    table.indexes.insert(index_name, Index { unique, columns });
                }
            }
        }

        let column_names: Vec<String> = table.columns.iter().map(|c| c.name.clone()).collect();
        table.checks = sqlite_checks(&sql, &column_names);
        schema.insert(name, table);
    }
    schema
}

/// The checks of a `create table` statement as SQLite keeps it (`sqlite_master.sql`, with the
/// columns `alter table` added): for each, the sorted columns it reads; sorted.
fn sqlite_checks(sql: &str, columns: &[String]) -> Vec<Vec<String>> {
    let tokens = sql_tokens(sql);
    let mut checks = Vec::new();
    let mut i = 0;
    while i < tokens.len() {
        if tokens[i].eq_ignore_ascii_case("check") && tokens.get(i + 1).is_some_and(|t| t == "(") {
            let mut depth = 0;
            let mut read = BTreeSet::new();
            for token in &tokens[i + 1..] {
                i += 1;
                match token.as_str() {
                    "(" => depth += 1,
                    ")" => {
                        depth -= 1;
                        if depth == 0 {
                            break;
                        }
                    }
                    word => {
                        if let Some(c) = columns.iter().find(|c| c.eq_ignore_ascii_case(word)) {
                            read.insert(c.clone());
                        }
                    }
                }
            }
            checks.push(read.into_iter().collect());
        }
        i += 1;
    }
    checks.sort();
    checks
}

/// Words, `"quoted"` names and parentheses of SQL text; comments and string literals dropped.
fn sql_tokens(sql: &str) -> Vec<String> {
    let chars: Vec<char> = sql.chars().collect();
    let mut tokens = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c == '-' && chars.get(i + 1) == Some(&'-') {
            while i < chars.len() && chars[i] != '\n' {
                i += 1;
            }
        } else if c == '/' && chars.get(i + 1) == Some(&'*') {
            i += 2;
            while i < chars.len() && !(chars[i] == '*' && chars.get(i + 1) == Some(&'/')) {
                i += 1;
            }
            i += 2;
        } else if c == '\'' || c == '"' {
            // A literal ('', doubled quotes inside) or a quoted name.
            let mut text = String::new();
            i += 1;
            while i < chars.len() {
                if chars[i] == c {
                    if chars.get(i + 1) == Some(&c) {
                        text.push(c);
                        i += 2;
                        continue;
                    }
                    break;
                }
                text.push(chars[i]);
                i += 1;
            }
            i += 1;
            if c == '"' {
                tokens.push(text);
            }
        } else if c.is_alphanumeric() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            tokens.push(chars[start..i].iter().collect());
        } else {
            if c == '(' || c == ')' {
                tokens.push(c.to_string());
            }
            i += 1;
        }
    }
    tokens
}

async fn describe_postgres(pool: &PgPool) -> Schema {
    let tables: Vec<String> = sqlx::query_scalar(
        "select table_name::text from information_schema.tables
          where table_schema = current_schema() and table_type = 'BASE TABLE'
            and table_name <> '_sqlx_migrations'",
    )
    .fetch_all(pool)
    .await
    .expect("postgres: the tables");
    let mut schema = Schema::new();
    for name in tables {
        let mut table = Table::default();
        let columns = sqlx::query(
            "select column_name::text as name, data_type::text as data_type,
                    is_nullable::text = 'NO' as not_null, column_default is not null as has_default,
                    is_identity::text = 'YES' as generated
               from information_schema.columns
              where table_schema = current_schema() and table_name = $1
              order by ordinal_position",
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("postgres: columns");
        table.columns = columns
            .iter()
            .map(|c| Column {
                name: c.get("name"),
                kind: postgres_kind(&c.get::<String, _>("data_type")),
                not_null: c.get("not_null"),
                has_default: c.get("has_default"),
                generated: c.get("generated"),
            })
            .collect();

        table.primary_key = sqlx::query_scalar(
            "select a.attname::text
               from pg_index i
              cross join lateral unnest(i.indkey::int2[]) with ordinality as k(attnum, ord)
               join pg_attribute a on a.attrelid = i.indrelid and a.attnum = k.attnum
              where i.indrelid = $1::text::regclass and i.indisprimary
              order by k.ord",
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("postgres: primary key");

        let fks = sqlx::query(
            "select c.conname::text as constraint_name, a.attname::text as from_column,
                    f.relname::text as to_table, fa.attname::text as to_column
               from pg_constraint c
              cross join lateral unnest(c.conkey, c.confkey) with ordinality as k(col, fcol, ord)
               join pg_attribute a on a.attrelid = c.conrelid and a.attnum = k.col
               join pg_class f on f.oid = c.confrelid
               join pg_attribute fa on fa.attrelid = c.confrelid and fa.attnum = k.fcol
              where c.contype = 'f' and c.conrelid = $1::text::regclass
              order by c.conname, k.ord",
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("postgres: foreign keys");
        let mut by_name: BTreeMap<String, ForeignKey> = BTreeMap::new();
        for fk in fks {
            let entry = by_name
                .entry(fk.get("constraint_name"))
                .or_insert_with(|| ForeignKey {
                    columns: vec![],
                    table: fk.get("to_table"),
                    references: vec![],
                });
            entry.columns.push(fk.get("from_column"));
            entry.references.push(fk.get("to_column"));
        }
        table.foreign_keys = by_name.into_values().collect();

        let indexes = sqlx::query(
            "select ic.relname::text as name, i.indisunique as is_unique,
                    i.indisprimary as is_primary,
                    exists (select 1 from pg_constraint u
                             where u.conindid = i.indexrelid and u.conrelid = i.indrelid
                               and u.contype = 'u') as is_constraint,
                    (select string_agg(a.attname::text, ',' order by k.ord)
                       from unnest(i.indkey::int2[]) with ordinality as k(attnum, ord)
                       join pg_attribute a on a.attrelid = i.indrelid and a.attnum = k.attnum)
                      as columns
               from pg_index i join pg_class ic on ic.oid = i.indexrelid
              where i.indrelid = $1::text::regclass",
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("postgres: indexes");
        for index in indexes {
            let columns: Vec<String> = index
                .get::<Option<String>, _>("columns")
                .unwrap_or_default()
                .split(',')
                .map(str::to_owned)
                .collect();
            if index.get("is_primary") {
                continue;
            }
            if index.get("is_constraint") {
                table.unique.insert(columns);
            } else {
                table.indexes.insert(
                    index.get("name"),
                    Index {
                        unique: index.get("is_unique"),
                        columns,
                    },
                );
            }
        }

        let checks: Vec<Option<String>> = sqlx::query_scalar(
            "select (select string_agg(a.attname::text, ',' order by a.attname::text)
                       from unnest(c.conkey) as k(attnum)
                       join pg_attribute a on a.attrelid = c.conrelid and a.attnum = k.attnum)
               from pg_constraint c
              where c.contype = 'c' and c.conrelid = $1::text::regclass",
        )
        .bind(&name)
        .fetch_all(pool)
        .await
        .expect("postgres: checks");
        table.checks = checks
            .into_iter()
            .map(|c| {
                c.map(|c| c.split(',').map(str::to_owned).collect())
                    .unwrap_or_default()
            })
            .collect();
        table.checks.sort();
        schema.insert(name, table);
    }
    schema
}

async fn sqlite_database(path: &Path) -> SqlitePool {
    let options = SqliteConnectOptions::new()
        .filename(path)
        .create_if_missing(true)
        .foreign_keys(true);
    SqlitePoolOptions::new()
        .max_connections(1)
        .connect_with(options)
        .await
        .expect("sqlite: open")
}

async fn migrator(folder: &str) -> Migrator {
    Migrator::new(Path::new(folder))
        .await
        .unwrap_or_else(|e| panic!("the migrations in {folder}: {e}"))
}

/// The SQLite schema with every migration applied.
async fn sqlite_schema_now() -> Schema {
    let dir = tempfile::tempdir().expect("dir");
    let pool = sqlite_database(&dir.path().join("schema.sqlite")).await;
    migrator(SQLITE_MIGRATIONS)
        .await
        .run(&pool)
        .await
        .expect("sqlite: migrate");
    let schema = describe_sqlite(&pool).await;
    pool.close().await;
    schema
}

fn assert_same(sqlite: &Schema, postgres: &Schema, when: &str) {
    let found = differences(sqlite, postgres);
    assert!(
        found.is_empty(),
        "{when}, the PostgreSQL schema differs from the SQLite one:\n  {}",
        found.join("\n  ")
    );
}

#[tokio::test]
async fn every_version_exists_in_both_folders() {
    let sqlite = migrator(SQLITE_MIGRATIONS).await;
    let postgres = migrator(POSTGRES_MIGRATIONS).await;
    let list = |m: &Migrator| {
        m.iter()
            .map(|m| (m.version, m.description.to_string()))
            .collect::<Vec<_>>()
    };
    assert_eq!(
        list(&sqlite),
        list(&postgres),
        "migrations/sqlite and migrations/postgres must hold the same versions and names"
    );
    assert!(
        sqlite.iter().count() >= 10,
        "the ten migrations of 2026 at least"
    );
    for m in postgres.iter() {
        assert!(
            !m.no_tx,
            "postgres migration {} runs outside a transaction: PostgreSQL needs no rebuild",
            m.version
        );
    }
}

/// The comparison itself: an unchanged description agrees with itself, and each kind of
/// change is reported naming its table and column.
#[tokio::test]
async fn the_comparison_reports_each_kind_of_difference() {
    let sqlite = sqlite_schema_now().await;
    assert!(
        sqlite.len() >= 16,
        "the sixteen tables of version 10 at least: {:?}",
        sqlite.keys()
    );
    assert!(differences(&sqlite, &sqlite).is_empty());

    let trace = sqlite.get("trace").expect("trace");
    assert_eq!(trace.primary_key, ["trace_id"]);
    assert!(trace.columns[0].generated, "trace_id is a rowid id");
    assert!(
        trace
            .columns
            .iter()
            .any(|c| c.name == "uploaded_at" && c.kind == Kind::Timestamp)
    );
    assert!(
        trace.indexes.contains_key("trace_by_tyre") && trace.indexes.contains_key("trace_by_kind")
    );
    for read in ["kind", "upload_format", "source_columns", "sample_count"] {
        assert!(
            trace.checks.contains(&vec![read.to_owned()]),
            "the check on trace.{read}: {:?}",
            trace.checks
        );
    }
    let raw = sqlite.get("trace_raw").expect("trace_raw");
    assert!(
        !raw.columns[0].generated,
        "trace_raw.trace_id is trace's id"
    );
    assert_eq!(
        sqlite.get("token").expect("token").unique,
        BTreeSet::from([vec!["token_hash".to_owned()]])
    );
    assert_eq!(
        sqlite.get("fit_job_item").expect("fit_job_item").checks,
        [vec!["fit_id".to_owned(), "problem".to_owned()]]
    );

    let changed = |change: &dyn Fn(&mut Schema)| {
        let mut other = sqlite.clone();
        change(&mut other);
        differences(&sqlite, &other)
    };
    type Change = Box<dyn Fn(&mut Schema)>;
    let cases: Vec<(&str, Change)> = vec![
        (
            "table trace, column load_n: the type is Real in sqlite, Text in postgres",
            edit_column("trace", "load_n", |c| c.kind = Kind::Text),
        ),
        (
            "table fit, column measured_at: the type is Timestamp in sqlite, Text in postgres",
            edit_column("fit", "measured_at", |c| c.kind = Kind::Text),
        ),
        (
            "table tyre, column class: not null is true in sqlite, false in postgres",
            edit_column("tyre", "class", |c| c.not_null = false),
        ),
        (
            "table fit_job, column job_id: generated (rowid id / identity) is true in sqlite, false in postgres",
            edit_column("fit_job", "job_id", |c| c.generated = false),
        ),
        (
            "table idempotency, column answer_final: has a default is true in sqlite, false in postgres",
            edit_column("idempotency", "answer_final", |c| c.has_default = false),
        ),
        (
            "table blob, column bytes: only in sqlite",
            edit_table("blob", |t| t.columns.retain(|c| c.name != "bytes")),
        ),
        (
            "table rig: columns in another order",
            edit_table("rig", |t| t.columns.swap(1, 2)),
        ),
        (
            "table fit_trace, column position: primary key (fit_id, position) in sqlite, (fit_id, trace_id) in postgres",
            edit_table("fit_trace", |t| t.primary_key[1] = "trace_id".into()),
        ),
        (
            "table result, column trace_id: foreign key (trace_id) → trace.(trace_id) only in sqlite",
            edit_table("result", |t| {
                t.foreign_keys.retain(|fk| fk.columns != ["trace_id"]);
            }),
        ),
        (
            "table token, column token_hash: unique (token_hash) only in sqlite",
            edit_table("token", |t| t.unique.clear()),
        ),
        (
            "table fit, index fit_by_content, column content_key: (tyre_id, model, content_key, fit_id) in sqlite, (tyre_id, model, trace_key, fit_id) in postgres",
            edit_table("fit", |t| {
                if let Some(index) = t.indexes.get_mut("fit_by_content") {
                    index.columns[2] = "trace_key".into();
                }
            }),
        ),
        (
            "table trace, index trace_by_kind (kind, trace_id): only in sqlite",
            edit_table("trace", |t| {
                t.indexes.remove("trace_by_kind");
            }),
        ),
        (
            "table fit_detail, column standards: checks differ",
            edit_table("fit_detail", |t| t.checks.retain(|c| c != &["standards"])),
        ),
        (
            "table fit_job_item: only in sqlite",
            Box::new(|s: &mut Schema| {
                s.remove("fit_job_item");
            }),
        ),
    ];
    for (expected, change) in &cases {
        let found = changed(change.as_ref());
        assert!(
            found.iter().any(|line| line.starts_with(expected)),
            "expected a line starting {expected:?}, got {found:#?}"
        );
    }
}

/// A change to one table of a description (for the cases above).
fn edit_table(
    table: &'static str,
    change: impl Fn(&mut Table) + 'static,
) -> Box<dyn Fn(&mut Schema)> {
    Box::new(move |schema: &mut Schema| {
        change(
            schema
                .get_mut(table)
                .unwrap_or_else(|| panic!("no table {table}")),
        );
    })
}

/// A change to one column of a description (for the cases above).
fn edit_column(
    table: &'static str,
    column: &'static str,
    change: impl Fn(&mut Column) + 'static,
) -> Box<dyn Fn(&mut Schema)> {
    edit_table(table, move |t| {
        change(
            t.columns
                .iter_mut()
                .find(|c| c.name == column)
                .unwrap_or_else(|| panic!("no column {table}.{column}")),
        );
    })
}

#[test]
fn checks_are_read_from_sqlite_text() {
    let columns: Vec<String> = ["a", "b", "class", "notes"].map(String::from).into();
    let sql = "create table t (
        a integer check (a between 1 and 2), -- check (notes) in a comment is no check
        class text not null check (class in ('a', 'b(', 'it''s')),
        b text, notes text, check ((a is null) != (\"b\" is null)), CHECK(json_valid(notes)))";
    assert_eq!(
        sqlite_checks(sql, &columns),
        [
            vec!["a".to_owned()],
            vec!["a".to_owned(), "b".to_owned()],
            vec!["class".to_owned()],
            vec!["notes".to_owned()],
        ]
    );
}

/// The skip without `RRLAB_TEST_POSTGRES_URL`, and the failure instead when
/// `RRLAB_REQUIRE_POSTGRES=1`, as the tests below meet them.
#[tokio::test]
async fn without_a_server_the_postgres_tests_skip_unless_required() {
    assert!(
        postgres::fresh_database_with_env(|_| None, "schema")
            .await
            .is_none()
    );
    let required = tokio::spawn(postgres::fresh_database_with_env(
        |key| (key == postgres::REQUIRE_VAR).then(|| "1".to_owned()),
        "schema",
    ))
    .await;
    let panic = required.expect_err("a missing server is a failure when required");
    let message = panic.into_panic();
    let message = message.downcast_ref::<String>().expect("a panic message");
    assert!(
        message.contains("RRLAB_REQUIRE_POSTGRES=1, so this is a failure"),
        "{message}"
    );
}

/// Both folders applied one version at a time (`run_to`), side by side: at every version the
/// two schemas agree.
#[tokio::test]
async fn postgres_matches_sqlite_at_every_version() {
    let Some(url) = postgres::fresh_database("schema_steps").await else {
        return;
    };
    let pg = postgres::connect(&url).await;
    let dir = tempfile::tempdir().expect("dir");
    let lite = sqlite_database(&dir.path().join("steps.sqlite")).await;
    let sqlite_migrator = migrator(SQLITE_MIGRATIONS).await;
    let postgres_migrator = migrator(POSTGRES_MIGRATIONS).await;
    let versions: Vec<i64> = postgres_migrator.iter().map(|m| m.version).collect();
    for (applied_count, &version) in versions.iter().enumerate() {
        sqlite_migrator
            .run_to(version, &lite)
            .await
            .unwrap_or_else(|e| panic!("sqlite: migrate to {version}: {e}"));
        postgres_migrator
            .run_to(version, &pg)
            .await
            .unwrap_or_else(|e| panic!("postgres: migrate to {version}: {e}"));
        let applied: Vec<i64> =
            sqlx::query_scalar("select version from _sqlx_migrations order by version")
                .fetch_all(&pg)
                .await
                .expect("postgres: applied versions");
        assert_eq!(
            applied.as_slice(),
            &versions[..=applied_count],
            "postgres: the versions applied after run_to({version})"
        );
        assert_same(
            &describe_sqlite(&lite).await,
            &describe_postgres(&pg).await,
            &format!("at version {version}"),
        );
    }
    lite.close().await;
    pg.close().await;
    postgres::drop_database(&url).await;
}

/// The whole folder at once, as a server's start applies it, then once more (nothing to do).
#[tokio::test]
async fn postgres_migrations_apply_in_one_run() {
    let Some(url) = postgres::fresh_database("schema_run").await else {
        return;
    };
    let pg = postgres::connect(&url).await;
    let postgres_migrator = migrator(POSTGRES_MIGRATIONS).await;
    postgres_migrator.run(&pg).await.expect("postgres: migrate");
    postgres_migrator
        .run(&pg)
        .await
        .expect("postgres: migrate again");
    assert_same(
        &sqlite_schema_now().await,
        &describe_postgres(&pg).await,
        "after all migrations",
    );
    pg.close().await;
    postgres::drop_database(&url).await;
}

/// What a PostgreSQL database migrated from an older version holds: 0006 lets class `other`
/// in, 0007 fills the content key of older fits from their traces' SHA-256 (sorted, as SQLite
/// does), and the JSON checks refuse text that is not JSON.
#[tokio::test]
async fn postgres_migrations_keep_and_fill_older_rows() {
    let Some(url) = postgres::fresh_database("schema_data").await else {
        return;
    };
    let pg = postgres::connect(&url).await;
    let postgres_migrator = migrator(POSTGRES_MIGRATIONS).await;
    postgres_migrator
        .run_to(5, &pg)
        .await
        .expect("postgres: migrate to 5");
    for statement in [
        "insert into tyre (tyre_id, class, created_by) values ('T', 'C1', 'lab')",
        "insert into rig (rig_id, name, kind, calibration) values ('D', 'drum', 'drum', '{}')",
    ] {
        sqlx::query(statement).execute(&pg).await.expect(statement);
    }
    let early_other = sqlx::query("insert into tyre (tyre_id, class) values ('B0', 'other')")
        .execute(&pg)
        .await;
    assert!(early_other.is_err(), "class other is refused before 0006");
    let not_json = sqlx::query(
        "insert into rig (rig_id, kind, calibration) values ('X', 'drum', '{not json')",
    )
    .execute(&pg)
    .await
    .expect_err("a calibration that is not JSON is refused");
    assert_eq!(
        not_json
            .as_database_error()
            .and_then(|e| e.code())
            .as_deref(),
        Some("23514"),
        "a check violation: {not_json}"
    );
    postgres_migrator
        .run_to(6, &pg)
        .await
        .expect("postgres: migrate to 6");
    sqlx::query("insert into tyre (tyre_id, class) values ('BIKE', 'other')")
        .execute(&pg)
        .await
        .expect("class other is accepted from 0006 on");
    let created_by: String = sqlx::query_scalar("select created_by from tyre where tyre_id = 'T'")
        .fetch_one(&pg)
        .await
        .expect("the older tyre");
    assert_eq!(created_by, "lab");

    // Trace 1 and 2 hold the same bytes (sha 'bb'), trace 3 other bytes ('aa'); fit 3 has none.
    for (id, sha) in [(1_i64, "bb"), (2, "bb"), (3, "aa")] {
        sqlx::query(
            "insert into trace (trace_id, kind, tyre_id, rig_id, upload_format, content_type,
                 source_columns, sample_count, t_start_s, duration_s, sample_rate_hz, raw_sha256, raw_bytes)
             values ($1, 'coastdown', 'T', 'D', 'csv', 'text/csv', '{}', 10, 0, 1, 10, $2, 100)",
        )
        .bind(id)
        .bind(sha)
        .execute(&pg)
        .await
        .expect("trace");
    }
    for (fit, traces) in [(1_i64, vec![1_i64, 3]), (2, vec![3, 2]), (3, vec![])] {
        sqlx::query(
            "insert into fit (fit_id, model, model_version, tyre_id, rig_id, trace_key, measured_at, warnings)
             values ($1, 'drum_coastdown', 'v', 'T', 'D', $2, '2026-12-01T00:00:00.000Z', '[]')",
        )
        .bind(fit)
        .bind(
            traces
                .iter()
                .map(i64::to_string)
                .collect::<Vec<_>>()
                .join(","),
        )
        .execute(&pg)
        .await
        .expect("fit");
        for (position, trace) in traces.iter().enumerate() {
            sqlx::query("insert into fit_trace (fit_id, trace_id, position) values ($1, $2, $3)")
                .bind(fit)
                .bind(trace)
                .bind(position as i64)
                .execute(&pg)
                .await
                .expect("fit_trace");
        }
    }
    // Fit 1 has a GUM budget in its standards, fit 2 standards without one, fit 3 no detail.
    for (fit, standards) in [
        (1_i64, r#"{"uncertainty_budget": {"combined": 2.5e-5}}"#),
        (2, r#"{"cr_n_per_kn": 5.0}"#),
    ] {
        sqlx::query(
            "insert into fit_detail (fit_id, options, rig_snapshot, report, standards)
             values ($1, '{}', '{}', '{}', $2)",
        )
        .bind(fit)
        .bind(standards)
        .execute(&pg)
        .await
        .expect("fit_detail");
    }
    postgres_migrator.run(&pg).await.expect("postgres: migrate");
    let combined: Vec<Option<f64>> =
        sqlx::query_scalar("select cr_steady_uc from fit order by fit_id")
            .fetch_all(&pg)
            .await
            .expect("combined uncertainties");
    assert_eq!(
        combined,
        [Some(2.5e-5), None, None],
        "filled from the stored budgets"
    );
    let keys: Vec<Option<String>> =
        sqlx::query_scalar("select content_key from fit order by fit_id")
            .fetch_all(&pg)
            .await
            .expect("keys");
    assert_eq!(
        keys,
        [Some("aa,bb".to_owned()), Some("aa,bb".to_owned()), None],
        "the content keys of the older fits"
    );
    // An id left out comes from the identity. (An identity does not count ids given
    // explicitly, as the fits above were: rows copied in with their ids need `setval` after.)
    let job: i64 = sqlx::query_scalar(
        "insert into fit_job (kind, request, created_by) values ('fit', '[]', 'lab') returning job_id",
    )
    .fetch_one(&pg)
    .await
    .expect("a job with a generated id");
    assert_eq!(job, 1);
    pg.close().await;
    postgres::drop_database(&url).await;
}
