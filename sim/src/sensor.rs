//! Camera sensor models applied to rendered frames, and camera placement.

use glam::{Affine3A, Quat, Vec3};
use navigator::Pose2;

/// `world_from_robot` as a 3D transform (robot frame on the floor).
pub fn world_from_robot(pose: &Pose2) -> Affine3A {
    Affine3A::from_rotation_translation(
        Quat::from_rotation_z(pose.yaw_rad as f32),
        Vec3::new(pose.x_m as f32, pose.y_m as f32, 0.0),
    )
}
