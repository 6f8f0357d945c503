//! The `rrlab` binary: configuration, logging, then the server (or a tool subcommand).

use clap::Parser;
use tracing_subscriber::EnvFilter;

use rrlab::config::{Cli, Command, TokenAction};

fn main() -> anyhow::Result<()> {
    rrlab::state::bound_allocator_arenas();
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(run())
}

async fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Openapi) => {
            print!("{}", rrlab::openapi::document());
            return Ok(());
        }
        Some(Command::Fit {
            files,
            rig_json,
            tyre_json,
            meta,
            model,
            options,
        }) => {
            let request = rrlab::client::OfflineFit {
                files,
                rig_json,
                tyre_json,
                meta,
                model,
                options,
            };
            return finish(rrlab::client::fit_offline(&request));
        }
        Some(Command::Upload {
            file,
            server,
            token_file,
            kind,
            tyre,
            rig,
            meta,
            fit,
            options,
            attempts,
        }) => {
            let token = match token_file {
                Some(path) => std::fs::read_to_string(&path)
                    .map_err(|e| anyhow::anyhow!("the token file {}: {e}", path.display()))?,
                None => std::env::var("RRLAB_TOKEN").map_err(|_| {
                    anyhow::anyhow!("give --token-file, or the token in RRLAB_TOKEN")
                })?,
            };
            let request = rrlab::client::UploadRequest {
                file,
                server,
                token,
                kind,
                tyre,
                rig,
                meta,
                fit,
                options,
                attempts,
            };
            return finish(rrlab::client::upload(&request).await);
        }
        Some(Command::SimulatePendulum { seed }) => {
            print!("{}", rrlab::sim::reference_pendulum_csv(seed)?);
            return Ok(());
        }
        Some(Command::SimulateDrumSet { dir, seed }) => {
            std::fs::create_dir_all(&dir)?;
            for (name, upload) in rrlab::sim::drum_reference_set(seed)? {
                let path = dir.join(format!("{name}.json"));
                std::fs::write(&path, serde_json::to_string(&upload)? + "\n")?;
                println!("{}", path.display());
            }
            return Ok(());
        }
        Some(Command::Token { action }) => return token_command(&cli.config, action).await,
        Some(Command::Backup { file }) => {
            let db = rrlab::db::open(&cli.config).await?;
            rrlab::db::backup(&db, &file).await?;
            db.close().await;
            eprintln!(
                "backup of {} written to {}",
                cli.config.database_display(),
                file.display()
            );
            return Ok(());
        }
        Some(Command::MigrateTo { url, to_blob_store }) => {
            return migrate_to(&cli.config, &url, &to_blob_store).await;
        }
        Some(Command::Serve) | None => {}
    }
    let filter = EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| EnvFilter::new("info,tower_http=info,sqlx=warn"));
    // Log lines go to stderr; stdout carries only what a person must read (the first-start
    // note), so either can be redirected on its own.
    match cli.config.log_format {
        rrlab::config::LogFormat::Text => tracing_subscriber::fmt()
            .with_writer(std::io::stderr)
            .with_env_filter(filter)
            .init(),
        // One JSON object a line, with the request span (method, path, request_id) on each.
        rrlab::config::LogFormat::Json => tracing_subscriber::fmt()
            .json()
            .with_writer(std::io::stderr)
            .with_current_span(true)
            .with_span_list(false)
            .with_env_filter(filter)
            .init(),
    }
    let config = cli.config;
    let listener = tokio::net::TcpListener::bind(config.bind)
        .await
        .map_err(|err| anyhow::anyhow!("cannot listen on {}: {err}", config.bind))?;
    tracing::info!(
        address = %listener.local_addr()?,
        database = %config.database_display(),
        "rrlab listening; API under /api/v1"
    );
    let (db, bootstrap) = rrlab::app::prepare(&config).await?;
    if let Some(bootstrap) = bootstrap {
        // The token itself only on a terminal: a redirected stdout is a log file, often
        // readable by others, and the token file already holds it (owner-only).
        use std::io::IsTerminal;
        if std::io::stdout().is_terminal() {
            println!(
                "\nFirst start: an admin token was created and written to {} (readable by you only):\n\n    {}\n\nUse it as `Authorization: Bearer <token>`; create more with `rrlab token create`.\n",
                bootstrap.file.display(),
                bootstrap.token
            );
        } else {
            println!(
                "First start: an admin token was created and written to {} (readable by you only). Use it as `Authorization: Bearer <token>`; create more with `rrlab token create`.",
                bootstrap.file.display()
            );
        }
    }
    rrlab::app::run(listener, db, config, rrlab::app::shutdown_signal()).await
}

/// Prints a client command's JSON, or its error, and exits with the command's code.
fn finish(result: Result<serde_json::Value, rrlab::client::ClientError>) -> anyhow::Result<()> {
    match result {
        Ok(value) => {
            println!("{}", serde_json::to_string_pretty(&value)?);
            Ok(())
        }
        Err(err) => {
            eprintln!("rrlab: {}", err.message);
            std::process::exit(err.code);
        }
    }
}

async fn token_command(config: &rrlab::config::Config, action: TokenAction) -> anyhow::Result<()> {
    let db = rrlab::db::open(config).await?;
    match action {
        TokenAction::Create { role, name } => {
            let token = rrlab::auth::new_token();
            let info =
                rrlab::db::tokens::create(&db, name.trim(), role, &token, "rrlab token create")
                    .await?;
            println!("{token}");
            eprintln!(
                "token {} '{}' ({}) created; it is shown only this once",
                info.token_id,
                info.name,
                info.role.as_str()
            );
        }
        TokenAction::List => {
            for t in rrlab::db::tokens::list(&db).await? {
                println!(
                    "{}\t{}\t{}\tcreated {}\tlast used {}\t{}",
                    t.token_id,
                    t.role.as_str(),
                    t.name,
                    t.created_at,
                    t.last_used_at
                        .map_or_else(|| "never".to_owned(), |at| at.to_string()),
                    t.revoked_at
                        .map_or_else(|| "active".to_owned(), |at| format!("revoked {at}"))
                );
            }
        }
        TokenAction::Revoke { token } => {
            // An id names one token; a name may be shared, so it must name exactly one.
            let token_id = match token.parse::<i64>() {
                Ok(id) => id,
                Err(_) => {
                    let ids = rrlab::db::tokens::live_ids_named(&db, &token).await?;
                    match ids.as_slice() {
                        [id] => *id,
                        [] => anyhow::bail!("no active token named '{token}'"),
                        many => anyhow::bail!(
                            "{} active tokens are named '{token}' (ids {many:?}): revoke one by its id",
                            many.len()
                        ),
                    }
                }
            };
            anyhow::ensure!(
                rrlab::db::tokens::revoke(&db, token_id).await?,
                "no active token with id {token_id}"
            );
            eprintln!("revoked token {token_id}");
        }
    }
    db.close().await;
    Ok(())
}

/// `rrlab migrate-to`: the SQLite deployment of `config` into the PostgreSQL one at `url`.
async fn migrate_to(
    config: &rrlab::config::Config,
    url: &str,
    to_blob_store: &rrlab::config::BlobLocation,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        config.postgres_url().is_none(),
        "--database names the SQLite file to copy from; the PostgreSQL URL goes after migrate-to"
    );
    anyhow::ensure!(
        config.database.exists(),
        "{} does not exist: nothing to migrate",
        config.database.display()
    );
    let timeout = std::time::Duration::from_secs(config.request_timeout_s.max(1));
    let source = rrlab::db::open(config).await?;
    let source_blobs = rrlab::db::blobs::Blobs::open(&config.blob_store, source.clone(), timeout)?;
    let mut target_config = config.clone();
    target_config.database = std::path::PathBuf::from(url);
    anyhow::ensure!(
        target_config.postgres_url().is_some(),
        "{url:?} is not a PostgreSQL URL (postgres://user:password@host:5432/database)"
    );
    let target = rrlab::db::open(&target_config).await?;
    let target_blobs = rrlab::db::blobs::Blobs::open(to_blob_store, target.clone(), timeout)?;
    let migrated =
        rrlab::db::migrate::migrate_to(&source, &source_blobs, &target, &target_blobs).await?;
    for (table, rows) in &migrated.tables {
        println!("{table:>14}  {rows} rows");
    }
    println!(
        "{:>14}  {} blobs, {} bytes, each read back and its SHA-256 checked",
        "blobs", migrated.blobs, migrated.blob_bytes
    );
    eprintln!(
        "copied {} into {}; start its servers with --database {} --blob-store {to_blob_store}",
        config.database.display(),
        target_config.database_display(),
        target_config.database_display(),
    );
    source.close().await;
    target.close().await;
    Ok(())
}
