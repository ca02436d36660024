//! `cleanbot-node`: the navigator as a network node. A robot (or `sim
//! SCENARIO --navigator ENDPOINT`) sends it camera frames and encoder
//! readings as ROS 2 messages over Zenoh and gets wheel commands back.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use anyhow::Result;
use clap::Parser;
use cleanbot_node::protocol;
use cleanbot_node::server::{NodeConfig, serve};

#[derive(Parser, Debug)]
#[command(
    name = "cleanbot-node",
    version,
    about = "The navigator as a network node (ROS 2 messages in CDR over Zenoh)"
)]
struct Cli {
    /// Endpoint to listen on (repeatable). Loopback unless told otherwise:
    /// `tcp/0.0.0.0:7447` serves every interface.
    #[arg(long, default_value = protocol::DEFAULT_ENDPOINT)]
    listen: Vec<String>,
    /// Namespace of the robot's topics.
    #[arg(long, default_value = protocol::DEFAULT_NAMESPACE)]
    namespace: String,
    /// A file holding the key peers must present (its first line); also
    /// CLEANBOT_NODE_KEY. Without one, any peer that reaches the endpoint is served.
    #[arg(long, value_name = "FILE")]
    key_file: Option<PathBuf>,
    /// Model folder (with manifest.json) for the networks the node runs;
    /// default CLEANBOT_MODELS, else assets/models next to the executable or
    /// in the current folder.
    #[arg(long, value_name = "DIR")]
    models: Option<PathBuf>,
    /// Largest message accepted, in bytes.
    #[arg(long, default_value_t = protocol::DEFAULT_MAX_MESSAGE_BYTES)]
    max_message_bytes: usize,
    /// Run networks on ONNX Runtime from this shared library instead of
    /// tract (also CLEANBOT_ONNXRUNTIME).
    #[arg(long, value_name = "LIB")]
    onnxruntime: Option<PathBuf>,
}

struct StderrLog;

impl log::Log for StderrLog {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        m.level() <= log::Level::Info && m.target().starts_with("cleanbot_node")
    }
    fn log(&self, r: &log::Record<'_>) {
        if self.enabled(r.metadata()) {
            let _ = writeln!(
                std::io::stderr(),
                "cleanbot-node {}: {}",
                r.level().as_str().to_lowercase(),
                r.args()
            );
        }
    }
    fn flush(&self) {}
}

fn default_models() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CLEANBOT_MODELS").filter(|p| !p.is_empty()) {
        return Some(PathBuf::from(p));
    }
    let beside = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(|d| d.join("assets/models")));
    [beside, Some(PathBuf::from("assets/models"))]
        .into_iter()
        .flatten()
        .find(|d| d.join("manifest.json").is_file())
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    log::set_logger(&StderrLog)
        .map(|()| log::set_max_level(log::LevelFilter::Info))
        .ok();
    match &cli.onnxruntime {
        Some(p) => cleanbot_node::models::use_onnxruntime(p)?,
        None => cleanbot_node::models::backend_from_env()?,
    }
    let key = protocol::read_key(cli.key_file.as_deref()).map_err(|e| anyhow::anyhow!("--key-file: {e}"))?;
    let cfg = NodeConfig {
        listen: cli.listen,
        namespace: cli.namespace,
        key,
        max_message_bytes: cli.max_message_bytes,
        models_dir: cli.models.or_else(default_models),
    };
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        let _ = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst));
    }
    serve(&cfg, &stop)?;
    Ok(())
}
