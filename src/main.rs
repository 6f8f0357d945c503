//! The `rrlab` binary: configuration, logging, then the server (or a tool subcommand).

use clap::Parser;
use tracing_subscriber::EnvFilter;

use rrlab::config::{Cli, Command};

#[tokio::main]
async fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Openapi) => {
            print!("{}", rrlab::openapi::document());
            return Ok(());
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
        Some(Command::Serve) | None => {}
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| EnvFilter::new("info,tower_http=info,sqlx=warn")),
        )
        .init();
    let config = cli.config;
    let listener = tokio::net::TcpListener::bind(config.bind)
        .await
        .map_err(|err| anyhow::anyhow!("cannot listen on {}: {err}", config.bind))?;
    tracing::info!(
        address = %listener.local_addr()?,
        database = %config.database.display(),
        "rrlab listening; API under /api/v1"
    );
    rrlab::app::serve(listener, config, rrlab::app::shutdown_signal()).await
}
