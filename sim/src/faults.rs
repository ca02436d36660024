//! Injected faults: what goes wrong between the robot's sensors, its link
//! and its base, seeded like every other random stream of a run.
//!
//! A scenario's `[faults]` table ([`FaultConfig`]) names them; the runner
//! asks a [`FaultInjector`] each frame whether the frame arrives, arrives
//! frozen or is lost, how late each command arrives, what the encoders
//! report and how much the wheels slip, and every fault is recorded with its
//! time in the report ([`FaultLog`]). With no `[faults]` table nothing is
//! drawn, so fault-free runs keep their random streams.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A window of simulated time.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Window {
    pub at_secs: f64,
    pub duration_secs: f64,
}

impl Window {
    pub fn contains(&self, t_secs: f64) -> bool {
        t_secs >= self.at_secs && t_secs < self.at_secs + self.duration_secs
    }
}

/// A stretch of time on slippery floor: every wheel's ground speed is its
/// rim speed times `1 - slip` on top of the scenario's own slip.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SlipBurst {
    pub at_secs: f64,
    pub duration_secs: f64,
    pub slip: f64,
}

impl SlipBurst {
    fn window(&self) -> Window {
        Window {
            at_secs: self.at_secs,
            duration_secs: self.duration_secs,
        }
    }
}

/// The `[faults]` table of a scenario. Every field is off by default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultConfig {
    /// Each frame is lost with this probability.
    pub drop_probability: f64,
    /// A burst of lost frames starts at a frame with this probability...
    pub burst_probability: f64,
    /// ...and loses this many frames, drawn uniformly from `[min, max]`.
    pub burst_frames: [u32; 2],
    /// The camera repeats its last image, with its old capture time.
    pub frozen: Vec<Window>,
    /// No frames at all.
    pub blackouts: Vec<Window>,
    /// A command is delayed by `latency_spike_secs` more than the modelled
    /// latency, every `latency_spike_every_secs` (the first at that time)...
    pub latency_spike_every_secs: f64,
    /// ...and at random with this probability per command.
    pub latency_spike_probability: f64,
    pub latency_spike_secs: f64,
    /// An encoder reading glitches with this probability: a count lost or
    /// counted twice (for good), or the counter read half its range off
    /// (a wrap at the wrong moment, for that reading only).
    pub encoder_glitch_probability: f64,
    pub slip_bursts: Vec<SlipBurst>,
}

/// Why a scenario's `[faults]` table is wrong: the key and what was expected.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultConfigError {
    pub field: String,
    pub reason: String,
}

fn probability(field: &str, p: f64) -> Result<(), FaultConfigError> {
    if (0.0..=1.0).contains(&p) {
        Ok(())
    } else {
        Err(FaultConfigError {
            field: field.into(),
            reason: format!("must be a probability in [0, 1], got {p}"),
        })
    }
}

fn seconds(field: &str, s: f64, max: f64) -> Result<(), FaultConfigError> {
    if s.is_finite() && (0.0..=max).contains(&s) {
        Ok(())
    } else {
        Err(FaultConfigError {
            field: field.into(),
            reason: format!("must be a time in [0, {max}] s, got {s}"),
        })
    }
}

/// Longest time any fault parameter may name (a day, the longest run).
const MAX_SECS: f64 = 86_400.0;

impl FaultConfig {
    /// Whether any fault is configured.
    pub fn any(&self) -> bool {
        *self != FaultConfig::default()
    }

    pub fn validate(&self) -> Result<(), FaultConfigError> {
        probability("faults.drop_probability", self.drop_probability)?;
        probability("faults.burst_probability", self.burst_probability)?;
        probability("faults.latency_spike_probability", self.latency_spike_probability)?;
        probability("faults.encoder_glitch_probability", self.encoder_glitch_probability)?;
        let [lo, hi] = self.burst_frames;
        if self.burst_probability > 0.0 && !(1 <= lo && lo <= hi && hi <= 10_000) {
            return Err(FaultConfigError {
                field: "faults.burst_frames".into(),
                reason: format!("must be [min, max] frames with 1 <= min <= max <= 10000, got [{lo}, {hi}]"),
            });
        }
        seconds(
            "faults.latency_spike_every_secs",
            self.latency_spike_every_secs,
            MAX_SECS,
        )?;
        seconds("faults.latency_spike_secs", self.latency_spike_secs, 60.0)?;
        for (name, windows) in [("frozen", &self.frozen), ("blackouts", &self.blackouts)] {
            for (i, w) in windows.iter().enumerate() {
                seconds(&format!("faults.{name}[{i}].at_secs"), w.at_secs, MAX_SECS)?;
                seconds(&format!("faults.{name}[{i}].duration_secs"), w.duration_secs, MAX_SECS)?;
            }
        }
        for (i, b) in self.slip_bursts.iter().enumerate() {
            seconds(&format!("faults.slip_bursts[{i}].at_secs"), b.at_secs, MAX_SECS)?;
            seconds(
                &format!("faults.slip_bursts[{i}].duration_secs"),
                b.duration_secs,
                MAX_SECS,
            )?;
            if !(b.slip.is_finite() && (0.0..=1.0).contains(&b.slip)) {
                return Err(FaultConfigError {
                    field: format!("faults.slip_bursts[{i}].slip"),
                    reason: format!("must be in [0, 1] (1: the wheels spin in place), got {}", b.slip),
                });
            }
        }
        Ok(())
    }
}

/// What reaches the navigator at a frame time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FrameFate {
    /// The frame just captured.
    Fresh,
    /// The last image again, with its old capture time.
    Frozen,
    /// Nothing.
    Lost,
}

/// Which wheel's counter glitched, and how.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum GlitchKind {
    /// A count lost, for good.
    Dropped,
    /// A count counted twice, for good.
    Doubled,
    /// The counter read half its range off, for this reading.
    Wrapped,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct EncoderGlitch {
    pub time_secs: f64,
    /// 0 left, 1 right.
    pub wheel: u8,
    pub kind: GlitchKind,
}

/// Every fault a run injected, and what the robot's side did about them.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FaultLog {
    /// Frames lost (dropped, in bursts, or in blackouts).
    pub frames_lost: u32,
    /// Start times of the bursts of lost frames.
    pub burst_starts_secs: Vec<f64>,
    /// Frames the camera delivered frozen.
    pub frames_frozen: u32,
    /// Times at which a command was delayed by a latency spike.
    pub latency_spikes_secs: Vec<f64>,
    pub encoder_glitches: Vec<EncoderGlitch>,
    /// The scenario's windows, as configured.
    pub frozen: Vec<Window>,
    pub blackouts: Vec<Window>,
    pub slip_bursts: Vec<SlipBurst>,
    /// Frames the navigator refused (too old, or not newer than the last).
    pub frames_refused: u32,
    /// Encoder readings the navigator's odometry refused as implausible.
    pub encoder_readings_refused: u64,
    /// Times at which the base's watchdog stopped the wheels because no
    /// fresh command had come for `base.watchdog_secs`.
    pub watchdog_stops_secs: Vec<f64>,
    /// Runs through a navigator node: when the link was lost (the node gone
    /// or silent) and when it came back.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub link_lost_secs: Vec<f64>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub link_resumed_secs: Vec<f64>,
}

/// Draws the faults of one run.
#[derive(Debug)]
pub struct FaultInjector {
    cfg: FaultConfig,
    /// Any fault configured (decided once, not per frame).
    enabled: bool,
    rng: ChaCha8Rng,
    burst_left: u32,
    next_spike_secs: f64,
    /// Permanent offsets of each counter from its true reading.
    encoder_offset: [u16; 2],
    last_true: Option<[u16; 2]>,
    pub log: FaultLog,
}

impl FaultInjector {
    pub fn new(cfg: &FaultConfig, seed: u64) -> Self {
        let log = FaultLog {
            frozen: cfg.frozen.clone(),
            blackouts: cfg.blackouts.clone(),
            slip_bursts: cfg.slip_bursts.clone(),
            ..FaultLog::default()
        };
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xFA01_7ED5),
            burst_left: 0,
            next_spike_secs: if cfg.latency_spike_every_secs > 0.0 {
                cfg.latency_spike_every_secs
            } else {
                f64::INFINITY
            },
            encoder_offset: [0; 2],
            last_true: None,
            enabled: cfg.any(),
            cfg: cfg.clone(),
            log,
        }
    }

    /// What the camera delivers at `t_secs`.
    pub fn frame(&mut self, t_secs: f64) -> FrameFate {
        if !self.enabled {
            return FrameFate::Fresh;
        }
        if self.cfg.blackouts.iter().any(|w| w.contains(t_secs)) {
            self.log.frames_lost += 1;
            return FrameFate::Lost;
        }
        if self.burst_left == 0 && self.cfg.burst_probability > 0.0 && self.rng.random_bool(self.cfg.burst_probability)
        {
            let [lo, hi] = self.cfg.burst_frames;
            self.burst_left = self.rng.random_range(lo..=hi);
            self.log.burst_starts_secs.push(t_secs);
        }
        if self.burst_left > 0 {
            self.burst_left -= 1;
            self.log.frames_lost += 1;
            return FrameFate::Lost;
        }
        if self.cfg.drop_probability > 0.0 && self.rng.random_bool(self.cfg.drop_probability) {
            self.log.frames_lost += 1;
            return FrameFate::Lost;
        }
        if self.cfg.frozen.iter().any(|w| w.contains(t_secs)) {
            self.log.frames_frozen += 1;
            return FrameFate::Frozen;
        }
        FrameFate::Fresh
    }

    /// Extra delay of a command sent at `t_secs`.
    pub fn command_delay_secs(&mut self, t_secs: f64) -> f64 {
        let mut spike = false;
        if t_secs + 1e-9 >= self.next_spike_secs {
            spike = true;
            while self.next_spike_secs <= t_secs + 1e-9 {
                self.next_spike_secs += self.cfg.latency_spike_every_secs;
            }
        }
        if self.cfg.latency_spike_probability > 0.0 && self.rng.random_bool(self.cfg.latency_spike_probability) {
            spike = true;
        }
        if spike {
            self.log.latency_spikes_secs.push(t_secs);
            self.cfg.latency_spike_secs
        } else {
            0.0
        }
    }

    /// The encoder counters as the base reports them, given the true ones.
    pub fn encoders(&mut self, t_secs: f64, truth: navigator::WheelEncoders) -> navigator::WheelEncoders {
        let true_ticks = [truth.left_ticks, truth.right_ticks];
        let last = self.last_true.replace(true_ticks);
        if self.cfg.encoder_glitch_probability <= 0.0 {
            return truth;
        }
        let mut shown = [
            true_ticks[0].wrapping_add(self.encoder_offset[0]),
            true_ticks[1].wrapping_add(self.encoder_offset[1]),
        ];
        if self.rng.random_bool(self.cfg.encoder_glitch_probability) {
            let wheel = usize::from(self.rng.random_bool(0.5));
            let kind = match self.rng.random_range(0..3u8) {
                0 => GlitchKind::Dropped,
                1 => GlitchKind::Doubled,
                _ => GlitchKind::Wrapped,
            };
            match kind {
                GlitchKind::Dropped => self.encoder_offset[wheel] = self.encoder_offset[wheel].wrapping_sub(1),
                GlitchKind::Doubled => {
                    let delta = last.map_or(0, |l| true_ticks[wheel].wrapping_sub(l[wheel]));
                    self.encoder_offset[wheel] = self.encoder_offset[wheel].wrapping_add(delta);
                }
                GlitchKind::Wrapped => shown[wheel] = shown[wheel].wrapping_add(32768),
            }
            if kind != GlitchKind::Wrapped {
                shown[wheel] = true_ticks[wheel].wrapping_add(self.encoder_offset[wheel]);
            }
            self.log.encoder_glitches.push(EncoderGlitch {
                time_secs: t_secs,
                wheel: wheel as u8,
                kind,
            });
        }
        navigator::WheelEncoders {
            left_ticks: shown[0],
            right_ticks: shown[1],
        }
    }

    /// Extra slip of the wheels at `t_secs`.
    pub fn extra_slip(&self, t_secs: f64) -> f64 {
        self.cfg
            .slip_bursts
            .iter()
            .filter(|b| b.window().contains(t_secs))
            .map(|b| b.slip)
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stress() -> FaultConfig {
        FaultConfig {
            drop_probability: 0.2,
            blackouts: vec![Window {
                at_secs: 5.0,
                duration_secs: 3.0,
            }],
            frozen: vec![Window {
                at_secs: 1.0,
                duration_secs: 0.5,
            }],
            latency_spike_every_secs: 10.0,
            latency_spike_secs: 0.3,
            ..FaultConfig::default()
        }
    }

    #[test]
    fn no_faults_draw_nothing_and_change_nothing() {
        let mut f = FaultInjector::new(&FaultConfig::default(), 1);
        let e = navigator::WheelEncoders {
            left_ticks: 7,
            right_ticks: 9,
        };
        for i in 0..1000 {
            let t = f64::from(i) * 0.1;
            assert_eq!(f.frame(t), FrameFate::Fresh);
            assert_eq!(f.command_delay_secs(t), 0.0);
            assert_eq!(f.encoders(t, e), e);
            assert_eq!(f.extra_slip(t), 0.0);
        }
        assert_eq!(f.log, FaultLog::default());
    }

    #[test]
    fn a_stress_profile_drops_a_fifth_blacks_out_its_window_and_spikes_every_ten_seconds() {
        let mut f = FaultInjector::new(&stress(), 3);
        let fates: Vec<(f64, FrameFate)> = (0..6000)
            .map(|i| {
                let t = f64::from(i) * 0.1;
                (t, f.frame(t))
            })
            .collect();
        assert!(
            fates
                .iter()
                .filter(|(t, _)| (5.0..8.0).contains(t))
                .all(|(_, x)| *x == FrameFate::Lost)
        );
        let lost = fates.iter().filter(|(_, x)| *x == FrameFate::Lost).count() as f64;
        // 30 blackout frames plus about a fifth of the other 5970.
        let dropped_share = (lost - 30.0) / 5970.0;
        assert!((dropped_share - 0.2).abs() < 0.02, "{dropped_share}");
        assert!(
            fates
                .iter()
                .any(|(t, x)| *t >= 1.0 && *t < 1.5 && *x == FrameFate::Frozen)
        );
        let spikes: Vec<f64> = (0..600)
            .map(|i| f64::from(i) * 0.1)
            .filter(|t| f.command_delay_secs(*t) > 0.0)
            .collect();
        assert_eq!(spikes.len(), 5, "{spikes:?}");
        assert!((spikes[0] - 10.0).abs() < 1e-6);
    }

    #[test]
    fn the_same_seed_draws_the_same_faults() {
        let run = |seed| {
            let mut f = FaultInjector::new(
                &FaultConfig {
                    encoder_glitch_probability: 0.05,
                    burst_probability: 0.02,
                    burst_frames: [2, 5],
                    ..stress()
                },
                seed,
            );
            for i in 0..2000u16 {
                let t = f64::from(i) * 0.1;
                f.frame(t);
                f.command_delay_secs(t);
                f.encoders(
                    t,
                    navigator::WheelEncoders {
                        left_ticks: i.wrapping_mul(30),
                        right_ticks: i.wrapping_mul(31),
                    },
                );
            }
            f.log
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
        assert!(!run(5).encoder_glitches.is_empty() && !run(5).burst_starts_secs.is_empty());
    }

    #[test]
    fn out_of_range_settings_name_their_key() {
        let bad = FaultConfig {
            drop_probability: 1.5,
            ..FaultConfig::default()
        };
        assert_eq!(
            bad.validate().map_err(|e| e.field),
            Err("faults.drop_probability".to_string())
        );
        let bad = FaultConfig {
            slip_bursts: vec![SlipBurst {
                at_secs: 1.0,
                duration_secs: f64::NAN,
                slip: 0.5,
            }],
            ..FaultConfig::default()
        };
        assert_eq!(
            bad.validate().map_err(|e| e.field),
            Err("faults.slip_bursts[0].duration_secs".to_string())
        );
        assert!(stress().validate().is_ok());
    }
}
