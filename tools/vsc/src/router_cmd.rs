//! `vsc router [--listen EP]...`: a zenoh router in this process (default
//! `tcp/127.0.0.1:7447`, multicast scouting off) for a fleet of rigs and
//! monitors in client mode. Prints one line when up; runs until SIGINT or
//! SIGTERM (a second one exits at once).

use std::sync::atomic::Ordering;
use std::time::Duration;

use anyhow::Context;
use vsc_telemetry::Router;

/// Arguments.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Endpoint to listen on (repeatable; default tcp/127.0.0.1:7447).
    #[arg(long = "listen", value_name = "EP")]
    listen: Vec<String>,
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let stop = vsc_telemetry::shutdown::termination_flag()?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")?;
    rt.block_on(async {
        let router = Router::start(&args.listen).await?;
        println!(
            "vsc router: zenoh router {} listening on {} (multicast scouting off); SIGINT/SIGTERM stops it",
            router.zid(),
            router.listen().join(", ")
        );
        while !stop.load(Ordering::Relaxed) {
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        router.close().await?;
        Ok(())
    })
}
