//! Camera sensor models applied to rendered frames, and camera placement.
//!
//! All models are off unless a scenario turns them on. RGB: exposure/gain
//! (applied inside the renderer, before clipping, as on a real sensor) and
//! Gaussian read noise. Depth: noise whose deviation grows with the square of
//! the distance (Kinect/Xtion-like, after Nguyen et al. 2012), range limits,
//! random dropouts and holes along depth discontinuities. The hole repair
//! (anisotropic diffusion) is robot-side and lives in the navigator.

use glam::{Affine3A, Quat, Vec3};
use navigator::Pose2;
use navigator::image::{DepthImage, RgbImage};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `world_from_robot` as a 3D transform (robot frame on the floor).
pub fn world_from_robot(pose: &Pose2) -> Affine3A {
    Affine3A::from_rotation_translation(
        Quat::from_rotation_z(pose.yaw_rad as f32),
        Vec3::new(pose.x_m as f32, pose.y_m as f32, 0.0),
    )
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RgbNoise {
    /// Exposure x gain relative to nominal (1 = as rendered).
    #[serde(default = "one")]
    pub exposure: f32,
    /// Standard deviation of additive read noise, in 8-bit levels.
    #[serde(default)]
    pub noise_std: f32,
}

fn one() -> f32 {
    1.0
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthNoise {
    /// Deviation at zero range, metres.
    #[serde(default = "default_sigma0")]
    pub sigma_base_m: f32,
    /// Growth of the deviation with range squared: `sigma = base + k z^2`.
    #[serde(default = "default_sigma_k")]
    pub sigma_per_m2: f32,
    /// Probability that a valid pixel drops out.
    #[serde(default)]
    pub dropout_prob: f32,
    /// Pixels next to a depth jump larger than this go missing (Kinect shadow); 0 disables.
    #[serde(default)]
    pub edge_hole_jump_m: f32,
    /// Valid range; outside it the sensor reports nothing. Defaults to the robot's.
    pub min_range_m: Option<f32>,
    pub max_range_m: Option<f32>,
}

fn default_sigma0() -> f32 {
    0.0012
}

fn default_sigma_k() -> f32 {
    0.0019
}

/// Noise per scenario; everything off by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorConfig {
    pub rgb: Option<RgbNoise>,
    pub depth: Option<DepthNoise>,
}

/// A seeded sensor model.
#[derive(Debug, Clone)]
pub struct SensorModel {
    config: SensorConfig,
    robot_range_m: Option<(f32, f32)>,
    rng: ChaCha8Rng,
    scratch: Vec<bool>,
}

/// Fast per-pixel noise from a 64-bit state (SplitMix64), seeded per frame.
struct FastNoise(u64);

impl FastNoise {
    #[inline]
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    #[inline]
    fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Approximately standard normal (sum of four uniforms, rescaled).
    #[inline]
    fn normal(&mut self) -> f32 {
        let x = self.next_u64();
        let s: u32 = (0..4).map(|k| ((x >> (16 * k)) & 0xffff) as u32).sum();
        (s as f32 / 65535.0 - 2.0) * 1.732_050_8
    }
}

impl SensorModel {
    pub fn new(config: SensorConfig, robot_range_m: Option<(f32, f32)>, seed: u64) -> Self {
        Self {
            config,
            robot_range_m,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x005E_450A),
            scratch: Vec::new(),
        }
    }

    pub fn config(&self) -> &SensorConfig {
        &self.config
    }

    /// Exposure the renderer should use.
    pub fn exposure(&self) -> f32 {
        self.config.rgb.map(|r| r.exposure).unwrap_or(1.0)
    }

    pub fn apply_rgb(&mut self, img: &mut RgbImage) {
        let Some(cfg) = self.config.rgb else {
            return;
        };
        if cfg.noise_std <= 0.0 {
            return;
        }
        let mut n = FastNoise(self.rng.random());
        for px in img.pixels_mut() {
            for c in px.iter_mut() {
                *c = (f32::from(*c) + cfg.noise_std * n.normal()).round().clamp(0.0, 255.0) as u8;
            }
        }
    }

    pub fn apply_depth(&mut self, depth: &mut DepthImage) {
        let Some(cfg) = self.config.depth else {
            return;
        };
        let (lo, hi) = match (cfg.min_range_m, cfg.max_range_m, self.robot_range_m) {
            (Some(a), Some(b), _) => (a, b),
            (a, b, Some((ra, rb))) => (a.unwrap_or(ra), b.unwrap_or(rb)),
            (a, b, None) => (a.unwrap_or(0.0), b.unwrap_or(f32::INFINITY)),
        };
        let (w, h) = (depth.width() as usize, depth.height() as usize);
        if cfg.edge_hole_jump_m > 0.0 {
            self.scratch.clear();
            self.scratch.resize(w * h, false);
            let px = depth.pixels();
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let d = px[i];
                    let jump = |j: usize| (px[j] - d).abs() > cfg.edge_hole_jump_m;
                    // The far side of a jump falls in the sensor's shadow.
                    let far_edge =
                        (x + 1 < w && jump(i + 1) && px[i + 1] < d) || (x > 0 && jump(i - 1) && px[i - 1] < d);
                    self.scratch[i] = far_edge;
                }
            }
        }
        let mut n = FastNoise(self.rng.random());
        let use_edges = cfg.edge_hole_jump_m > 0.0;
        for (i, d) in depth.pixels_mut().iter_mut().enumerate() {
            if *d <= 0.0 {
                continue;
            }
            if *d < lo
                || *d > hi
                || (use_edges && self.scratch[i])
                || (cfg.dropout_prob > 0.0 && n.uniform() < cfg.dropout_prob)
            {
                *d = 0.0;
                continue;
            }
            let sigma = cfg.sigma_base_m + cfg.sigma_per_m2 * *d * *d;
            *d = (*d + sigma * n.normal()).max(0.001);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_noise_grows_with_range_and_respects_limits() {
        let cfg = SensorConfig {
            rgb: None,
            depth: Some(DepthNoise {
                sigma_base_m: 0.001,
                sigma_per_m2: 0.002,
                dropout_prob: 0.0,
                edge_hole_jump_m: 0.0,
                min_range_m: None,
                max_range_m: None,
            }),
        };
        let mut m = SensorModel::new(cfg, Some((0.8, 3.5)), 1);
        let spread = |m: &mut SensorModel, z: f32| {
            let mut d = DepthImage::filled(100, 100, z);
            m.apply_depth(&mut d);
            let v: Vec<f32> = d.pixels().to_vec();
            let mean = v.iter().sum::<f32>() / v.len() as f32;
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / v.len() as f32).sqrt()
        };
        let near = spread(&mut m, 1.0);
        let far = spread(&mut m, 3.0);
        assert!((near - 0.003).abs() < 0.0006, "sigma at 1 m: {near}");
        assert!((far - 0.019).abs() < 0.003, "sigma at 3 m: {far}");
        let mut d = DepthImage::filled(4, 1, 0.5);
        m.apply_depth(&mut d);
        assert!(d.pixels().iter().all(|x| *x == 0.0), "below the 0.8 m minimum range");
    }

    #[test]
    fn rgb_noise_is_seeded() {
        let cfg = SensorConfig {
            rgb: Some(RgbNoise {
                exposure: 1.0,
                noise_std: 4.0,
            }),
            depth: None,
        };
        let base = RgbImage::filled(32, 32, [100, 100, 100]);
        let run = |seed| {
            let mut img = base.clone();
            SensorModel::new(cfg, None, seed).apply_rgb(&mut img);
            img
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }
}
