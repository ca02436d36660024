//! `sim SCENARIO --navigator ENDPOINT`: the robot drives through a navigator
//! node (`cleanbot-node`) over Zenoh instead of the navigator in this
//! process. The simulator is the robot side: it publishes each frame, the
//! encoder reading and what its own (oracle) perception made of the frame,
//! and applies the command that comes back.
//!
//! - **Lockstep** (the default): each step waits for its reply, then the
//!   scenario's modelled latency applies, so the run equals the in-process
//!   run (every report field but `timing`).
//! - **Real time**: the simulation keeps wall-clock pace, commands apply as
//!   they arrive, and the measured round trip is the latency.
//!
//! When the node goes away (its liveliness token drops, or no reply comes in
//! time) the link is lost: no command comes, the base's watchdog stops the
//! wheels, the simulation keeps wall-clock pace, and the report's faults
//! record when. When the node is back, the setup is sent again and the run
//! resumes on a fresh navigator.
//!
//! The transport is built only with the `offload` feature
//! (`cargo build --release --features sim/offload`); without it
//! `--navigator` says so.

use std::time::Duration;

/// How the simulator waits for the node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkMode {
    Lockstep,
    RealTime,
}

impl std::str::FromStr for LinkMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "lockstep" => Ok(LinkMode::Lockstep),
            "realtime" | "real-time" | "real_time" => Ok(LinkMode::RealTime),
            _ => Err(format!("`{s}`: expected `lockstep` or `realtime`")),
        }
    }
}

/// Where the node is and how to talk to it.
#[derive(Clone, Debug)]
pub struct NodeLinkOptions {
    /// The node's endpoint, e.g. `tcp/127.0.0.1:7447`.
    pub endpoint: String,
    pub namespace: String,
    pub key: Option<String>,
    pub mode: LinkMode,
    /// How long to wait for the node at the start (and for a setup reply).
    pub connect_timeout: Duration,
    /// How long a step may go unanswered before the link counts as lost
    /// (lockstep; the node's networks run inside it).
    pub reply_timeout: Duration,
}

impl NodeLinkOptions {
    pub fn new(endpoint: &str) -> Self {
        Self {
            endpoint: endpoint.to_string(),
            namespace: "cleanbot".into(),
            key: None,
            mode: LinkMode::Lockstep,
            connect_timeout: Duration::from_secs(20),
            reply_timeout: Duration::from_secs(10),
        }
    }
}

pub use crate::scenario::report::LinkTiming;

#[derive(Debug, thiserror::Error)]
pub enum LinkFailure {
    #[error(
        "--navigator: this sim was built without the navigator link; build it with \
         `cargo build --release --features sim/offload` (and `cleanbot-node` with `cargo build --release -p cleanbot-node`)"
    )]
    NotBuilt,
    #[error("--navigator: {0}")]
    Setup(String),
    #[error("navigator node: {0}")]
    Failed(String),
}

#[cfg(feature = "offload")]
pub use imp::RemoteNavigator;

#[cfg(feature = "offload")]
mod imp {
    use std::time::{Duration, Instant};

    use cleanbot_node::client::{Link, LinkConfig};
    use cleanbot_node::protocol::{Setup, StepMessages, StepResult};
    use navigator::telemetry::{RunSummary, StepReport};

    use super::{LinkFailure, LinkMode, LinkTiming, NodeLinkOptions};

    /// The robot side of a run through the node.
    pub struct RemoteNavigator {
        link: Link,
        opts: NodeLinkOptions,
        setup: Setup,
        up: bool,
        lost_at: Vec<f64>,
        resumed_at: Vec<f64>,
        round_trips_ms: Vec<f64>,
        timing: LinkTiming,
        image_bytes: u64,
        step_bytes: u64,
        /// Real time: when each unanswered step went out.
        in_flight: Vec<(i64, Instant)>,
    }

    impl std::fmt::Debug for RemoteNavigator {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.debug_struct("RemoteNavigator").field("opts", &self.opts).finish()
        }
    }

    impl RemoteNavigator {
        /// Connects, waits for the node and sends the setup.
        pub fn connect(opts: &NodeLinkOptions, setup: Setup) -> Result<Self, LinkFailure> {
            let link = Link::open(LinkConfig {
                connect: opts.endpoint.clone(),
                namespace: opts.namespace.clone(),
                key: opts.key.clone(),
            })
            .map_err(|e| LinkFailure::Setup(e.to_string()))?;
            if !link.wait_for_node(opts.connect_timeout) {
                return Err(LinkFailure::Setup(format!(
                    "no navigator node answers on {} (namespace `{}`) within {:.0} s: start one with \
                     `cleanbot-node --listen {}`",
                    opts.endpoint,
                    opts.namespace,
                    opts.connect_timeout.as_secs_f64(),
                    opts.endpoint
                )));
            }
            link.setup(&setup, opts.connect_timeout)
                .map_err(|e| LinkFailure::Setup(e.to_string()))?;
            Ok(Self {
                link,
                opts: opts.clone(),
                setup,
                up: true,
                lost_at: Vec::new(),
                resumed_at: Vec::new(),
                round_trips_ms: Vec::new(),
                timing: LinkTiming {
                    mode: match opts.mode {
                        LinkMode::Lockstep => "lockstep".into(),
                        LinkMode::RealTime => "realtime".into(),
                    },
                    endpoint: opts.endpoint.clone(),
                    ..LinkTiming::default()
                },
                image_bytes: 0,
                step_bytes: 0,
                in_flight: Vec::new(),
            })
        }

        pub fn mode(&self) -> LinkMode {
            self.opts.mode
        }

        /// Whether the link is up (a lost link paces the run at wall-clock time).
        pub fn is_up(&self) -> bool {
            self.up
        }

        fn lose(&mut self, t_secs: f64, why: &str) {
            if self.up {
                self.up = false;
                self.lost_at.push(t_secs);
                self.in_flight.clear();
                eprintln!("navigator link lost at {t_secs:.2} s: {why}");
            }
        }

        /// Brings a lost link back when the node is up again.
        fn try_resume(&mut self, t_secs: f64) -> Result<(), LinkFailure> {
            if self.up || !self.link.node_alive() {
                return Ok(());
            }
            match self.link.setup(&self.setup, self.opts.connect_timeout) {
                Ok(()) => {
                    self.up = true;
                    self.resumed_at.push(t_secs);
                    eprintln!("navigator link back at {t_secs:.2} s (a fresh navigator on the node)");
                    Ok(())
                }
                Err(cleanbot_node::client::LinkError::SetupRefused(r)) => Err(LinkFailure::Setup(r)),
                Err(_) => Ok(()),
            }
        }

        fn accept(&mut self, result: StepResult) -> Result<Option<StepReport>, LinkFailure> {
            self.timing.replies += 1;
            match result {
                StepResult::Stepped(r) => Ok(Some(*r)),
                StepResult::Refused { reason } => {
                    self.timing.refused += 1;
                    eprintln!("navigator node refused a step: {reason}");
                    Ok(None)
                }
                StepResult::Failed { error } => Err(LinkFailure::Failed(error)),
            }
        }

        fn send(&mut self, msgs: &StepMessages, t_secs: f64) -> bool {
            self.timing.steps_sent += 1;
            self.image_bytes += msgs.image_bytes as u64;
            self.step_bytes += msgs.messages.iter().map(|m| m.1.len() as u64).sum::<u64>();
            if let Err(e) = self.link.send(msgs) {
                self.lose(t_secs, &e.to_string());
                return false;
            }
            true
        }

        /// Lockstep: sends one step and waits for its reply. `None` when the
        /// link is down or the node refused the step (no command).
        pub fn step(
            &mut self,
            msgs: &StepMessages,
            now_nanos: i64,
            t_secs: f64,
        ) -> Result<Option<StepReport>, LinkFailure> {
            self.try_resume(t_secs)?;
            if !self.up || !self.send(msgs, t_secs) {
                return Ok(None);
            }
            let sent = Instant::now();
            let deadline = sent + self.opts.reply_timeout;
            loop {
                if let Some(r) = self.link.recv(Duration::from_millis(20)) {
                    if r.run != self.setup.run || r.answers_nanos != now_nanos {
                        continue;
                    }
                    self.round_trips_ms.push(sent.elapsed().as_secs_f64() * 1e3);
                    return self.accept(r.result);
                }
                if !self.link.node_alive() {
                    self.lose(t_secs, "the node's liveliness token is gone");
                    return Ok(None);
                }
                if Instant::now() >= deadline {
                    self.lose(
                        t_secs,
                        &format!("no reply within {:.1} s", self.opts.reply_timeout.as_secs_f64()),
                    );
                    return Ok(None);
                }
            }
        }

        /// Real time: sends one step without waiting.
        pub fn send_step(&mut self, msgs: &StepMessages, now_nanos: i64, t_secs: f64) -> Result<(), LinkFailure> {
            self.try_resume(t_secs)?;
            if self.up && self.send(msgs, t_secs) {
                self.in_flight.push((now_nanos, Instant::now()));
                // A step unanswered this long will not be answered.
                self.in_flight.retain(|(_, at)| at.elapsed() < self.opts.reply_timeout);
            }
            if self.up && !self.link.node_alive() {
                self.lose(t_secs, "the node's liveliness token is gone");
            }
            Ok(())
        }

        /// Real time: the newest reply that has arrived, if any.
        pub fn poll(&mut self, t_secs: f64) -> Result<Option<StepReport>, LinkFailure> {
            let mut newest = None;
            while let Some(r) = self.link.try_recv() {
                if r.run != self.setup.run {
                    continue;
                }
                if let Some(k) = self.in_flight.iter().position(|(n, _)| *n == r.answers_nanos) {
                    self.round_trips_ms
                        .push(self.in_flight[k].1.elapsed().as_secs_f64() * 1e3);
                    self.in_flight.drain(..=k);
                }
                newest = self.accept(r.result)?.or(newest);
            }
            if self.up && !self.link.node_alive() {
                self.lose(t_secs, "the node's liveliness token is gone");
            }
            Ok(newest)
        }

        /// The node's summary of the run (`None` when the link is down at the end).
        pub fn summary(&self) -> Option<RunSummary> {
            if !self.up {
                return None;
            }
            self.link.summary(&self.setup.run, self.opts.connect_timeout).ok()
        }

        pub fn lost_at(&self) -> &[f64] {
            &self.lost_at
        }

        pub fn resumed_at(&self) -> &[f64] {
            &self.resumed_at
        }

        pub fn timing(&self) -> LinkTiming {
            let mut t = self.timing.clone();
            t.round_trip_ms = crate::scenario::report::Stats::of(&self.round_trips_ms);
            let mut sorted = self.round_trips_ms.clone();
            sorted.sort_by(f64::total_cmp);
            t.round_trip_p99_ms = sorted
                .get(((sorted.len() as f64 * 0.99).ceil() as usize).saturating_sub(1))
                .copied()
                .unwrap_or(f64::NAN);
            let n = t.steps_sent.max(1) as f64;
            t.image_bytes_mean = self.image_bytes as f64 / n;
            t.step_bytes_mean = self.step_bytes as f64 / n;
            t
        }
    }
}

#[cfg(not(feature = "offload"))]
pub use stub::RemoteNavigator;

/// Without the transport there is no remote navigator: connecting says how
/// to build one, and nothing else can be reached.
#[cfg(not(feature = "offload"))]
mod stub {
    use cleanbot_node::protocol::{Setup, StepMessages};
    use navigator::telemetry::{RunSummary, StepReport};

    use super::{LinkFailure, LinkMode, LinkTiming, NodeLinkOptions};

    #[derive(Debug)]
    pub struct RemoteNavigator(std::convert::Infallible);

    impl RemoteNavigator {
        pub fn connect(_opts: &NodeLinkOptions, _setup: Setup) -> Result<Self, LinkFailure> {
            Err(LinkFailure::NotBuilt)
        }
        pub fn mode(&self) -> LinkMode {
            match self.0 {}
        }
        pub fn is_up(&self) -> bool {
            match self.0 {}
        }
        pub fn step(&mut self, _: &StepMessages, _: i64, _: f64) -> Result<Option<StepReport>, LinkFailure> {
            match self.0 {}
        }
        pub fn send_step(&mut self, _: &StepMessages, _: i64, _: f64) -> Result<(), LinkFailure> {
            match self.0 {}
        }
        pub fn poll(&mut self, _: f64) -> Result<Option<StepReport>, LinkFailure> {
            match self.0 {}
        }
        pub fn summary(&self) -> Option<RunSummary> {
            match self.0 {}
        }
        pub fn lost_at(&self) -> &[f64] {
            match self.0 {}
        }
        pub fn resumed_at(&self) -> &[f64] {
            match self.0 {}
        }
        pub fn timing(&self) -> LinkTiming {
            match self.0 {}
        }
    }
}
