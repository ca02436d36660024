use std::path::Path;
fn main() {
    let world = sim::world::World::from_file(Path::new(&std::env::args().nth(1).unwrap()), 1).unwrap();
    let robot = sim::robot::RobotSpec::builtin(&std::env::args().nth(2).unwrap_or("turtlebot2".into())).unwrap().unwrap();
    let gpu = sim::render::Gpu::new().unwrap();
    let mut r = sim::render::Renderer::new(gpu, &world).unwrap();
    println!("triangles {}", r.triangle_count());
    let s = &world.spawns[0];
    let pose = navigator::Pose2::new(s.x_m as f64, s.y_m as f64, s.yaw_rad as f64);
    for (w, h) in [(160, 120), (320, 240), (640, 480)] {
        let k = robot.camera.intrinsics(w, h);
        let rfc = robot.camera.robot_from_camera(robot.camera.pan_rad, robot.camera.tilt_rad);
        let wfr = glam::Affine3A::from_rotation_translation(glam::Quat::from_rotation_z(pose.yaw_rad as f32), glam::Vec3::new(pose.x_m as f32, pose.y_m as f32, 0.0));
        let view = sim::render::CameraView { intrinsics: k, world_from_camera: wfr * rfc };
        let mut f = r.render(&view).unwrap();
        let t = std::time::Instant::now();
        for _ in 0..100 { r.render_into(&view, &mut f).unwrap(); }
        println!("{w}x{h}: {:?} per frame", t.elapsed() / 100);
        sim::dump::save_frame(Path::new("/tmp/render"), &format!("v{w}"), &f, 8.0).unwrap();
    }
}
