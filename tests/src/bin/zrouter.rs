//! A bare Zenoh router for the fault tests (what `zenohd` is without its plugins): routes
//! between client sessions until killed. Takes the shared Zenoh flags, e.g.
//! `zrouter --listen tcp/127.0.0.1:7447`.

use clap::Parser;
use protocol::transport::{Mode, ZenohArgs};

#[derive(Parser)]
#[command(name = "zrouter", about = "A bare Zenoh router for tests")]
struct Cli {
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn main() -> anyhow::Result<()> {
    // Logs to stderr like every tiltfuse binary (`RUST_LOG`; zenoh's own lines from `warn`).
    protocol::transport::init_logging(protocol::transport::LogFormat::Text);
    let mut args = Cli::parse().zenoh;
    args.mode = Mode::Router;
    let _session = args.open()?;
    loop {
        std::thread::park();
    }
}
