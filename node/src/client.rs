//! The robot side's link to a navigator node: sends each step's messages,
//! receives the replies, and watches the node's liveliness token.
//! Reconnection is Zenoh's: the session keeps retrying the node's endpoint
//! with backoff (250 ms doubling to 4 s) while it is away.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use navigator::telemetry::RunSummary;
use zenoh::Wait;
use zenoh::pubsub::Publisher;
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use crate::protocol::{Keys, Setup, SetupReply, StepMessages, StepReply, Topic};
use crate::server::zenoh_config;
use crate::wire::{Message, StringMsg};

/// How to reach the node.
#[derive(Clone, Debug)]
pub struct LinkConfig {
    /// The node's endpoint, e.g. `tcp/127.0.0.1:7447`.
    pub connect: String,
    pub namespace: String,
    /// The key the node requires, if any.
    pub key: Option<String>,
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("{0}")]
    Config(String),
    #[error("zenoh: {0}")]
    Zenoh(String),
    #[error("the navigator node refused the setup: {0}")]
    SetupRefused(String),
    #[error(
        "no answer from a navigator node on {endpoint} within {secs} s (is `cleanbot-node` running there, with the same --namespace?)"
    )]
    NoAnswer { endpoint: String, secs: f64 },
    #[error("the navigator node's reply is not understood: {0}")]
    BadReply(String),
}

fn zerr(e: impl std::fmt::Display) -> LinkError {
    LinkError::Zenoh(e.to_string())
}

/// A connected link.
pub struct Link {
    cfg: LinkConfig,
    keys: Keys,
    session: zenoh::Session,
    publishers: Vec<(Topic, Publisher<'static>)>,
    replies: mpsc::Receiver<StepReply>,
    alive: Arc<AtomicBool>,
    _subscribers: (zenoh::pubsub::Subscriber<()>, zenoh::pubsub::Subscriber<()>),
}

impl std::fmt::Debug for Link {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Link").field("cfg", &self.cfg).finish()
    }
}

impl Link {
    /// Opens a session towards the node (it need not be up yet).
    pub fn open(cfg: LinkConfig) -> Result<Self, LinkError> {
        let keys = Keys::new(&cfg.namespace).map_err(LinkError::Config)?;
        let zcfg = zenoh_config(&[], std::slice::from_ref(&cfg.connect), usize::MAX / 8).map_err(LinkError::Config)?;
        let session = zenoh::open(zcfg).wait().map_err(zerr)?;
        let (tx, replies) = mpsc::channel();
        let steps = session
            .declare_subscriber(keys.key(Topic::Step))
            .callback(move |s: Sample| {
                let bytes = s.payload().to_bytes();
                if let Ok(m) = StringMsg::decode(&bytes)
                    && let Ok(r) = serde_json::from_str::<StepReply>(&m.data)
                {
                    let _ = tx.send(r);
                }
            })
            .wait()
            .map_err(zerr)?;
        let alive = Arc::new(AtomicBool::new(false));
        let liveliness = {
            let alive = Arc::clone(&alive);
            session
                .liveliness()
                .declare_subscriber(keys.key(Topic::Alive))
                .history(true)
                .callback(move |s: Sample| {
                    alive.store(s.kind() == SampleKind::Put, Ordering::SeqCst);
                })
                .wait()
                .map_err(zerr)?
        };
        let mut publishers = Vec::new();
        for topic in Topic::INPUTS {
            let p = session
                .declare_publisher(keys.key(topic))
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(zerr)?;
            publishers.push((topic, p));
        }
        Ok(Self {
            cfg,
            keys,
            session,
            publishers,
            replies,
            alive,
            _subscribers: (steps, liveliness),
        })
    }

    /// Whether the node's liveliness token is up.
    pub fn node_alive(&self) -> bool {
        self.alive.load(Ordering::SeqCst)
    }

    /// Waits up to `timeout` for the node to come up.
    pub fn wait_for_node(&self, timeout: Duration) -> bool {
        let until = Instant::now() + timeout;
        while !self.node_alive() {
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        true
    }

    fn attachment(&self) -> Option<Vec<u8>> {
        self.cfg.key.as_ref().map(|k| k.as_bytes().to_vec())
    }

    fn query(&self, topic: Topic, payload: Vec<u8>, timeout: Duration) -> Result<Vec<u8>, LinkError> {
        let mut get = self.session.get(self.keys.key(topic)).payload(payload).timeout(timeout);
        if let Some(a) = self.attachment() {
            get = get.attachment(a);
        }
        let replies = get.wait().map_err(zerr)?;
        while let Ok(reply) = replies.recv() {
            if let Ok(sample) = reply.result() {
                let bytes = sample.payload().to_bytes();
                return StringMsg::decode(&bytes)
                    .map(|m| m.data.into_bytes())
                    .map_err(|e| LinkError::BadReply(e.to_string()));
            }
        }
        Err(LinkError::NoAnswer {
            endpoint: self.cfg.connect.clone(),
            secs: timeout.as_secs_f64(),
        })
    }

    /// Sends the setup and waits for the node to accept it; this drops any
    /// reply still queued from before.
    pub fn setup(&self, setup: &Setup, timeout: Duration) -> Result<(), LinkError> {
        let data = serde_json::to_string(setup).map_err(|e| LinkError::Config(e.to_string()))?;
        let bytes = self.query(Topic::Setup, StringMsg { data }.encode(), timeout)?;
        while self.replies.try_recv().is_ok() {}
        match serde_json::from_slice::<SetupReply>(&bytes).map_err(|e| LinkError::BadReply(e.to_string()))? {
            SetupReply::Ready { run } if run == setup.run => Ok(()),
            SetupReply::Ready { run } => Err(LinkError::BadReply(format!(
                "the node set up run `{run}`, not `{}`",
                setup.run
            ))),
            SetupReply::Refused { reason } => Err(LinkError::SetupRefused(reason)),
        }
    }

    /// Publishes one step's messages in order.
    pub fn send(&self, step: &StepMessages) -> Result<(), LinkError> {
        let attachment = self.attachment();
        for (topic, bytes) in &step.messages {
            let Some((_, p)) = self.publishers.iter().find(|(t, _)| t == topic) else {
                continue;
            };
            let mut put = p.put(bytes.clone());
            if let Some(a) = &attachment {
                put = put.attachment(a.clone());
            }
            put.wait().map_err(zerr)?;
        }
        Ok(())
    }

    /// The next step reply, waiting up to `timeout`.
    pub fn recv(&self, timeout: Duration) -> Option<StepReply> {
        self.replies.recv_timeout(timeout).ok()
    }

    /// A step reply if one has arrived.
    pub fn try_recv(&self) -> Option<StepReply> {
        self.replies.try_recv().ok()
    }

    /// The node's summary of run `run`.
    pub fn summary(&self, run: &str, timeout: Duration) -> Result<RunSummary, LinkError> {
        let bytes = self.query(Topic::Summary, StringMsg { data: run.to_string() }.encode(), timeout)?;
        serde_json::from_slice(&bytes).map_err(|e| LinkError::BadReply(e.to_string()))
    }
}
