//! The robot-side host of the navigator.
//!
//! - [`models`]: model folders (manifest, sha256) and the inference backend,
//!   for whoever runs the navigator's learned perception: the simulator in
//!   process, or the node.
//! - [`wire`] and [`protocol`]: ROS 2 messages in CDR and what the robot and
//!   the node say to each other, independent of the transport.
//! - `server` and `client` (feature `transport`): the navigator node over
//!   Zenoh, and the robot side's link to it.

#[cfg(feature = "transport")]
pub mod client;
pub mod models;
pub mod protocol;
#[cfg(feature = "transport")]
pub mod server;
pub mod wire;
