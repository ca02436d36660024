//! Triangle meshes built in code from the world: floors, walls, ceiling,
//! fixture and obstacle parts, and litter items.

use std::collections::HashMap;

use bytemuck::{Pod, Zeroable};
use glam::{Vec2, Vec3};
use navigator::perception::LitterClass;

use crate::scene::{self, Look, Part, Shape, Tex, hash01};
use crate::world::{InstanceId, Litter, World};

/// GPU vertex: world position, Lambert irradiance baked from the world's
/// lights (the lights and the geometry are static), surface coordinates in
/// metres, material index and instance id.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct Vertex {
    pub position: [f32; 3],
    pub irradiance: [f32; 3],
    pub uv: [f32; 2],
    pub material: u32,
    pub instance: u32,
}

/// A vertex before lighting is baked.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BuildVertex {
    pub position: Vec3,
    pub normal: Vec3,
    pub uv: Vec2,
    pub material: u32,
    pub instance: u32,
}

/// Longest edge of large flat surfaces after tessellation, so that per-vertex
/// lighting follows point-light falloff smoothly.
pub const MAX_EDGE_M: f32 = 1.0;

/// GPU material: `color.rgb` + texture scale in `.w`, `color2.rgb` + texture code in `.w`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Pod, Zeroable)]
pub struct GpuMaterial {
    pub color: [f32; 4],
    pub color2: [f32; 4],
}

/// Most materials one world may use (the shader's uniform array size).
pub const MAX_MATERIALS: usize = 512;

/// Deduplicating material table.
#[derive(Debug, Default)]
pub struct MaterialTable {
    pub entries: Vec<GpuMaterial>,
    index: HashMap<[u32; 8], u32>,
}

impl MaterialTable {
    pub fn get(&mut self, look: &Look) -> u32 {
        let m = GpuMaterial {
            color: [look.color[0], look.color[1], look.color[2], look.scale_m],
            color2: [
                look.color2[0],
                look.color2[1],
                look.color2[2],
                look.texture as u32 as f32,
            ],
        };
        let key: [u32; 8] = bytemuck::cast([m.color, m.color2]);
        *self.index.entry(key).or_insert_with(|| {
            self.entries.push(m);
            (self.entries.len() - 1) as u32
        })
    }
}

/// Accumulates triangles.
#[derive(Debug, Default)]
pub struct MeshBuilder {
    pub vertices: Vec<BuildVertex>,
}

impl MeshBuilder {
    fn vert(&mut self, p: Vec3, n: Vec3, uv: Vec2, material: u32, instance: InstanceId) {
        self.vertices.push(BuildVertex {
            position: p,
            normal: n,
            uv,
            material,
            instance,
        });
    }

    /// Triangle with per-vertex normals, wound counter-clockwise seen from `facing`.
    #[allow(clippy::too_many_arguments)]
    fn tri(&mut self, p: [Vec3; 3], n: [Vec3; 3], uv: [Vec2; 3], facing: Vec3, material: u32, instance: InstanceId) {
        let geo = (p[1] - p[0]).cross(p[2] - p[0]);
        if geo.length_squared() < 1e-14 {
            return;
        }
        let order: [usize; 3] = if geo.dot(facing) >= 0.0 { [0, 1, 2] } else { [0, 2, 1] };
        for i in order {
            self.vert(p[i], n[i], uv[i], material, instance);
        }
    }

    /// Planar quad `p0..p3` (in order around it) facing `normal`, split into
    /// a grid of cells no longer than [`MAX_EDGE_M`].
    pub fn quad(&mut self, p: [Vec3; 4], uv: [Vec2; 4], normal: Vec3, material: u32, instance: InstanceId) {
        let n = [normal; 3];
        let nu = ((p[1] - p[0]).length().max((p[2] - p[3]).length()) / MAX_EDGE_M)
            .ceil()
            .max(1.0) as u32;
        let nv = ((p[3] - p[0]).length().max((p[2] - p[1]).length()) / MAX_EDGE_M)
            .ceil()
            .max(1.0) as u32;
        let at = |i: u32, j: u32| -> (Vec3, Vec2) {
            let (a, b) = (i as f32 / nu as f32, j as f32 / nv as f32);
            let bottom = p[0].lerp(p[1], a);
            let top = p[3].lerp(p[2], a);
            let uvb = uv[0].lerp(uv[1], a);
            let uvt = uv[3].lerp(uv[2], a);
            (bottom.lerp(top, b), uvb.lerp(uvt, b))
        };
        for i in 0..nu {
            for j in 0..nv {
                let (q0, t0) = at(i, j);
                let (q1, t1) = at(i + 1, j);
                let (q2, t2) = at(i + 1, j + 1);
                let (q3, t3) = at(i, j + 1);
                self.tri([q0, q1, q2], n, [t0, t1, t2], normal, material, instance);
                self.tri([q0, q2, q3], n, [t0, t2, t3], normal, material, instance);
            }
        }
    }

    /// Both sides of a quad (thin sheets).
    pub fn quad_two_sided(&mut self, p: [Vec3; 4], uv: [Vec2; 4], normal: Vec3, material: u32, instance: InstanceId) {
        self.quad(p, uv, normal, material, instance);
        self.quad(p, uv, -normal, material, instance);
    }

    /// Oriented box with surface coordinates in metres on every face.
    pub fn cuboid(&mut self, center: Vec3, axes: [Vec3; 3], half: Vec3, material: u32, instance: InstanceId) {
        let h = [half.x, half.y, half.z];
        for a in 0..3 {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            for s in [-1.0f32, 1.0] {
                let n = axes[a] * s;
                let fc = center + n * h[a];
                let (ub, uc) = (axes[b] * h[b], axes[c] * h[c]);
                let p = [fc - ub - uc, fc + ub - uc, fc + ub + uc, fc - ub + uc];
                // Surface coordinates: horizontal extent along u, height along v where possible.
                let uv = |q: Vec3| -> Vec2 {
                    let rel = q - center;
                    if n.z.abs() > 0.9 {
                        Vec2::new(q.x, q.y)
                    } else {
                        let horiz = if axes[b].z.abs() < 0.5 { axes[b] } else { axes[c] };
                        Vec2::new(rel.dot(horiz) + center.x + center.y, q.z)
                    }
                };
                self.quad(p, [uv(p[0]), uv(p[1]), uv(p[2]), uv(p[3])], n, material, instance);
            }
        }
    }

    /// Frustum with smooth sides and flat caps.
    #[allow(clippy::too_many_arguments)]
    pub fn cylinder(
        &mut self,
        base: Vec3,
        axis: Vec3,
        r0: f32,
        r1: f32,
        length: f32,
        segments: u32,
        material: u32,
        instance: InstanceId,
    ) {
        let axis = axis.normalize();
        let (e1, e2) = axis.any_orthonormal_pair();
        let top = base + axis * length;
        let slope = (r0 - r1) / length.max(1e-6);
        let ring = |k: u32| -> (Vec3, Vec3) {
            let a = k as f32 / segments as f32 * std::f32::consts::TAU;
            let radial = e1 * a.cos() + e2 * a.sin();
            (radial, (radial + axis * slope).normalize())
        };
        let circumference = std::f32::consts::TAU * r0.max(r1);
        for k in 0..segments {
            let (ra, na) = ring(k);
            let (rb, nb) = ring(k + 1);
            let ua = k as f32 / segments as f32 * circumference;
            let ub = (k + 1) as f32 / segments as f32 * circumference;
            let (p0, p1, p2, p3) = (base + ra * r0, base + rb * r0, top + rb * r1, top + ra * r1);
            let facing = (ra + rb).normalize();
            self.tri(
                [p0, p1, p2],
                [na, nb, nb],
                [Vec2::new(ua, 0.0), Vec2::new(ub, 0.0), Vec2::new(ub, length)],
                facing,
                material,
                instance,
            );
            self.tri(
                [p0, p2, p3],
                [na, nb, na],
                [Vec2::new(ua, 0.0), Vec2::new(ub, length), Vec2::new(ua, length)],
                facing,
                material,
                instance,
            );
            // Caps: surface coordinates centred on the axis (used by the clock face).
            let cap_uv = |r: Vec3, rad: f32| Vec2::new(r.dot(e1) * rad, r.dot(e2) * rad);
            self.tri(
                [top, top + ra * r1, top + rb * r1],
                [axis; 3],
                [Vec2::ZERO, cap_uv(ra, r1), cap_uv(rb, r1)],
                axis,
                material,
                instance,
            );
            self.tri(
                [base, base + rb * r0, base + ra * r0],
                [-axis; 3],
                [Vec2::ZERO, cap_uv(rb, r0), cap_uv(ra, r0)],
                -axis,
                material,
                instance,
            );
        }
    }

    /// UV sphere with an optional radial displacement `bump(unit_dir) -> factor`.
    #[allow(clippy::too_many_arguments)]
    pub fn sphere(
        &mut self,
        center: Vec3,
        radius: Vec3,
        rings: u32,
        segments: u32,
        material: u32,
        instance: InstanceId,
        bump: &dyn Fn(Vec3) -> f32,
    ) {
        let point = |i: u32, j: u32| -> Vec3 {
            let theta = i as f32 / rings as f32 * std::f32::consts::PI;
            let phi = j as f32 / segments as f32 * std::f32::consts::TAU;
            let d = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            center + d * radius * bump(d)
        };
        for i in 0..rings {
            for j in 0..segments {
                let p = [point(i, j), point(i + 1, j), point(i + 1, j + 1), point(i, j + 1)];
                let uv = |q: Vec3| Vec2::new(q.x + q.z, q.y + q.z);
                for t in [[0usize, 1, 2], [0, 2, 3]] {
                    let (a, b, c) = (p[t[0]], p[t[1]], p[t[2]]);
                    let n = (b - a).cross(c - a);
                    let outward = ((a + b + c) / 3.0 - center).normalize_or_zero();
                    if n.length_squared() < 1e-14 {
                        continue;
                    }
                    let n = if n.dot(outward) < 0.0 {
                        -n.normalize()
                    } else {
                        n.normalize()
                    };
                    self.tri([a, b, c], [n; 3], [uv(a), uv(b), uv(c)], outward, material, instance);
                }
            }
        }
    }

    /// A horizontal polygon at height `z`, facing up or down: cut into grid
    /// cells of [`MAX_EDGE_M`], each cell's piece triangulated by ear clipping.
    pub fn polygon(&mut self, poly: &[Vec2], z: f32, up: bool, material: u32, instance: InstanceId) {
        let normal = if up { Vec3::Z } else { -Vec3::Z };
        let lo = poly.iter().fold(Vec2::splat(f32::INFINITY), |a, p| a.min(*p));
        let hi = poly.iter().fold(Vec2::splat(f32::NEG_INFINITY), |a, p| a.max(*p));
        let cells = ((hi - lo) / MAX_EDGE_M).ceil().max(Vec2::ONE);
        let step = (hi - lo) / cells;
        for i in 0..cells.x as u32 {
            for j in 0..cells.y as u32 {
                let c0 = lo + step * Vec2::new(i as f32, j as f32);
                let piece = clip_to_rect(poly, c0, c0 + step);
                if piece.len() < 3 {
                    continue;
                }
                for [a, b, c] in triangulate(&piece) {
                    let t = [piece[a], piece[b], piece[c]];
                    let p = [t[0].extend(z), t[1].extend(z), t[2].extend(z)];
                    self.tri(p, [normal; 3], t, normal, material, instance);
                }
            }
        }
    }

    pub fn triangle_count(&self) -> usize {
        self.vertices.len() / 3
    }
}

/// Sutherland-Hodgman clip of a polygon against an axis-aligned rectangle.
pub fn clip_to_rect(poly: &[Vec2], lo: Vec2, hi: Vec2) -> Vec<Vec2> {
    let mut out: Vec<Vec2> = poly.to_vec();
    // (axis, bound, keep_greater)
    for (axis, bound, greater) in [(0, lo.x, true), (0, hi.x, false), (1, lo.y, true), (1, hi.y, false)] {
        let inside = |p: Vec2| if greater { p[axis] >= bound } else { p[axis] <= bound };
        let input = std::mem::take(&mut out);
        for k in 0..input.len() {
            let (a, b) = (input[k], input[(k + 1) % input.len()]);
            let (ia, ib) = (inside(a), inside(b));
            if ia {
                out.push(a);
            }
            if ia != ib {
                let t = (bound - a[axis]) / (b[axis] - a[axis]);
                out.push(a.lerp(b, t));
            }
        }
        if out.is_empty() {
            break;
        }
    }
    out.dedup_by(|a, b| a.distance(*b) < 1e-6);
    if out.len() > 1 && out[0].distance(out[out.len() - 1]) < 1e-6 {
        out.pop();
    }
    out
}

/// Ear-clipping triangulation of a simple polygon (either winding).
pub fn triangulate(poly: &[Vec2]) -> Vec<[usize; 3]> {
    let n = poly.len();
    if n < 3 {
        return Vec::new();
    }
    let ccw = crate::world::geom2::signed_area2(poly) > 0.0;
    let mut idx: Vec<usize> = if ccw { (0..n).collect() } else { (0..n).rev().collect() };
    let mut out = Vec::with_capacity(n - 2);
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let mut guard = 0;
    while idx.len() > 3 && guard < 10 * n * n {
        guard += 1;
        let m = idx.len();
        let mut clipped = false;
        for i in 0..m {
            let (ia, ib, ic) = (idx[(i + m - 1) % m], idx[i], idx[(i + 1) % m]);
            let (a, b, c) = (poly[ia], poly[ib], poly[ic]);
            if cross(a, b, c) <= 1e-9 {
                continue;
            }
            let inside = idx.iter().any(|&j| {
                if j == ia || j == ib || j == ic {
                    return false;
                }
                let p = poly[j];
                cross(a, b, p) >= 0.0 && cross(b, c, p) >= 0.0 && cross(c, a, p) >= 0.0
            });
            if inside {
                continue;
            }
            out.push([ia, ib, ic]);
            idx.remove(i);
            clipped = true;
            break;
        }
        if !clipped {
            break;
        }
    }
    if idx.len() == 3 {
        out.push([idx[0], idx[1], idx[2]]);
    }
    out
}

/// Draw range of one litter item in the litter vertex buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LitterRange {
    pub instance: InstanceId,
    pub first_vertex: u32,
    pub vertex_count: u32,
}

/// Everything the renderer uploads for a world.
#[derive(Debug)]
pub struct WorldMesh {
    pub static_vertices: Vec<Vertex>,
    pub litter_vertices: Vec<Vertex>,
    pub litter_ranges: Vec<LitterRange>,
    pub materials: Vec<GpuMaterial>,
}

impl WorldMesh {
    pub fn triangle_count(&self) -> usize {
        (self.static_vertices.len() + self.litter_vertices.len()) / 3
    }
}

fn add_part(mb: &mut MeshBuilder, mats: &mut MaterialTable, part: &Part) {
    let m = mats.get(&part.look);
    match part.shape {
        Shape::Box { center, axes, half } => mb.cuboid(center, axes, half, m, part.instance),
        Shape::Cylinder {
            base,
            axis,
            radius_base,
            radius_top,
            length,
        } => {
            let segs = ((radius_base.max(radius_top) * 120.0) as u32).clamp(8, 24);
            mb.cylinder(base, axis, radius_base, radius_top, length, segs, m, part.instance)
        }
        Shape::Sphere { center, radius } => {
            let id = part.instance;
            let bump = move |d: Vec3| 1.0 + 0.12 * ((d.x * 7.0 + id as f32).sin() * (d.y * 5.0).cos());
            mb.sphere(center, Vec3::splat(radius), 6, 10, m, part.instance, &bump)
        }
    }
}

/// Builds the static and litter meshes of a world.
pub fn build_world_mesh(world: &World) -> WorldMesh {
    let mut mats = MaterialTable::default();
    let mut mb = MeshBuilder::default();
    let look_of = |i: usize| {
        let m = &world.materials[i];
        Look::new(m.color, m.color2, texture_code(m.texture), m.scale_m)
    };
    for f in &world.floors {
        let m = mats.get(&look_of(f.material));
        mb.polygon(&f.polygon, 0.0, true, m, f.instance);
    }
    if let Some(c) = &world.ceiling {
        let m = mats.get(&look_of(c.material));
        for f in &world.floors {
            mb.polygon(&f.polygon, c.height_m, false, m, c.instance);
        }
    }
    for w in &world.walls {
        let m = mats.get(&look_of(w.material));
        let d = w.direction();
        let axes = [d.extend(0.0), d.perp().extend(0.0), Vec3::Z];
        for r in w.piece_rects() {
            mb.cuboid(
                r.center.extend(0.5 * w.height_m),
                axes,
                Vec3::new(r.half_extents.x, r.half_extents.y, 0.5 * w.height_m),
                m,
                w.instance,
            );
        }
    }
    for part in scene::world_parts(world) {
        add_part(&mut mb, &mut mats, &part);
    }
    let static_vertices = bake_lighting(world, &std::mem::take(&mut mb.vertices));
    let mut litter_ranges = Vec::with_capacity(world.litter.len());
    for l in &world.litter {
        let first = mb.vertices.len() as u32;
        add_litter(&mut mb, &mut mats, l);
        litter_ranges.push(LitterRange {
            instance: l.instance,
            first_vertex: first,
            vertex_count: mb.vertices.len() as u32 - first,
        });
    }
    WorldMesh {
        static_vertices,
        litter_vertices: bake_lighting(world, &mb.vertices),
        litter_ranges,
        materials: mats.entries,
    }
}

/// Lambert irradiance at each vertex from the world's ambient level and point
/// lights (`E = ambient + sum I cos(theta) / d^2`, d clamped at 0.3 m).
pub fn bake_lighting(world: &World, vertices: &[BuildVertex]) -> Vec<Vertex> {
    vertices
        .iter()
        .map(|v| {
            let mut e = Vec3::splat(world.ambient);
            for l in &world.lights {
                let d = l.position - v.position;
                let d2 = d.length_squared().max(0.09);
                let cos = v.normal.dot(d / d2.sqrt()).max(0.0);
                e += Vec3::from(l.color) * (l.intensity * cos / d2);
            }
            Vertex {
                position: v.position.to_array(),
                irradiance: e.to_array(),
                uv: v.uv.to_array(),
                material: v.material,
                instance: v.instance,
            }
        })
        .collect()
}

fn texture_code(t: crate::world::TextureKind) -> Tex {
    use crate::world::TextureKind as K;
    match t {
        K::Flat => Tex::Flat,
        K::Paint => Tex::Paint,
        K::Tiles => Tex::Tiles,
        K::Wood => Tex::Wood,
        K::Carpet => Tex::Carpet,
        K::Concrete => Tex::Concrete,
    }
}

/// Litter shapes: crumpled paper balls and sheets; banana and orange peel;
/// wrappers and crumb clusters. The variant follows from the instance id.
fn add_litter(mb: &mut MeshBuilder, mats: &mut MaterialTable, l: &Litter) {
    let id = l.instance;
    let r = 0.5 * l.size_m;
    let c = l.position;
    let (s, co) = l.yaw_rad.sin_cos();
    let local = |x: f32, y: f32, z: f32| Vec3::new(c.x + co * x - s * y, c.y + s * x + co * y, z);
    let variant = hash01(id, 1);
    match l.class {
        LitterClass::Paper => {
            let tint = 0.88 + 0.1 * hash01(id, 2);
            let look = Look::new(
                [tint, tint, tint * 0.97],
                [tint * 0.8, tint * 0.8, tint * 0.78],
                Tex::Paper,
                0.02,
            );
            let m = mats.get(&look);
            if variant < 0.6 {
                // Crumpled ball.
                let seed = id as f32;
                let bump = move |d: Vec3| {
                    0.75 + 0.25
                        * ((d.x * 9.0 + seed).sin() * (d.y * 7.0 - seed).cos() + (d.z * 11.0 + 0.5 * seed).sin())
                            .abs()
                            .min(1.0)
                };
                mb.sphere(local(0.0, 0.0, 0.8 * r), Vec3::new(r, r, 0.8 * r), 6, 10, m, id, &bump);
            } else {
                // A sheet crumpled into a low relief.
                let n = 5;
                let (hw, hd) = (r, 0.75 * r);
                let h = |i: i32, j: i32| {
                    0.004 + 0.012 * r / 0.04 * hash01(id, 10 + (i * 7 + j) as u32) * ((i + j) % 2) as f32
                };
                for i in 0..n {
                    for j in 0..n {
                        let x0 = -hw + 2.0 * hw * i as f32 / n as f32;
                        let x1 = -hw + 2.0 * hw * (i + 1) as f32 / n as f32;
                        let y0 = -hd + 2.0 * hd * j as f32 / n as f32;
                        let y1 = -hd + 2.0 * hd * (j + 1) as f32 / n as f32;
                        let p = [
                            local(x0, y0, h(i, j)),
                            local(x1, y0, h(i + 1, j)),
                            local(x1, y1, h(i + 1, j + 1)),
                            local(x0, y1, h(i, j + 1)),
                        ];
                        let uv = [
                            Vec2::new(x0, y0),
                            Vec2::new(x1, y0),
                            Vec2::new(x1, y1),
                            Vec2::new(x0, y1),
                        ];
                        let nrm = (p[1] - p[0]).cross(p[3] - p[0]).normalize_or_zero();
                        let nrm = if nrm.z < 0.0 { -nrm } else { nrm };
                        mb.quad_two_sided(p, uv, nrm, m, id);
                    }
                }
            }
        }
        LitterClass::Peel => {
            if variant < 0.55 {
                // Banana peel: three or four curved strips from a stem.
                let look = Look::new([0.92, 0.78, 0.15], [0.35, 0.22, 0.05], Tex::Peel, 0.01);
                let m = mats.get(&look);
                let strips = 3 + (hash01(id, 3) * 2.0) as u32;
                for k in 0..strips {
                    let a = k as f32 / strips as f32 * std::f32::consts::TAU + hash01(id, 20 + k);
                    let (dx, dy) = (a.cos(), a.sin());
                    let (px, py) = (-dy, dx);
                    let segs = 5;
                    let width = 0.28 * r;
                    for q in 0..segs {
                        let t0 = q as f32 / segs as f32;
                        let t1 = (q + 1) as f32 / segs as f32;
                        let lift = |t: f32| 0.004 + 0.35 * r * (t * std::f32::consts::PI).sin() * (1.0 - 0.5 * t);
                        let w0 = width * (1.0 - 0.6 * t0);
                        let w1 = width * (1.0 - 0.6 * t1);
                        let (x0, y0) = (dx * r * t0, dy * r * t0);
                        let (x1, y1) = (dx * r * t1, dy * r * t1);
                        let p = [
                            local(x0 - px * w0, y0 - py * w0, lift(t0)),
                            local(x1 - px * w1, y1 - py * w1, lift(t1)),
                            local(x1 + px * w1, y1 + py * w1, lift(t1)),
                            local(x0 + px * w0, y0 + py * w0, lift(t0)),
                        ];
                        let uv = [
                            Vec2::new(t0 * r, 0.0),
                            Vec2::new(t1 * r, 0.0),
                            Vec2::new(t1 * r, w1),
                            Vec2::new(t0 * r, w0),
                        ];
                        let nrm = (p[1] - p[0]).cross(p[3] - p[0]).normalize_or_zero();
                        let nrm = if nrm.z < 0.0 { -nrm } else { nrm };
                        mb.quad_two_sided(p, uv, nrm, m, id);
                    }
                }
                mb.cuboid(
                    local(0.0, 0.0, 0.012),
                    [Vec3::X, Vec3::Y, Vec3::Z],
                    Vec3::new(0.12 * r, 0.12 * r, 0.012),
                    mats.get(&Look::flat([0.3, 0.22, 0.08])),
                    id,
                );
            } else {
                // Orange peel: curved pieces (sections of a hollow sphere).
                let look = Look::new([0.95, 0.5, 0.08], [0.98, 0.85, 0.6], Tex::Peel, 0.006);
                let m = mats.get(&look);
                let pieces = 2 + (hash01(id, 4) * 3.0) as u32;
                for k in 0..pieces {
                    let a = k as f32 / pieces as f32 * std::f32::consts::TAU + hash01(id, 30 + k);
                    let off = 0.45 * r;
                    let pc = local(off * a.cos(), off * a.sin(), 0.0);
                    let pr = 0.45 * r;
                    let bowl = |d: Vec3| if d.z < 0.0 { 0.0 } else { 1.0 };
                    mb.sphere(
                        pc + Vec3::Z * 0.002,
                        Vec3::new(pr, pr * 0.8, 0.45 * pr),
                        3,
                        8,
                        m,
                        id,
                        &bowl,
                    );
                }
            }
        }
        LitterClass::Rubbish => {
            if variant < 0.5 {
                // Wrapper: a crinkled, brightly printed sheet.
                let c1 = [hash01(id, 5), hash01(id, 6) * 0.6, hash01(id, 7)];
                let look = Look::new(c1, [0.85, 0.85, 0.9], Tex::Wrapper, 0.015);
                let m = mats.get(&look);
                let n = 4;
                let (hw, hd) = (r, 0.55 * r);
                for i in 0..n {
                    for j in 0..n {
                        let f = |i: i32, j: i32| 0.003 + 0.01 * hash01(id, 50 + (i * 5 + j) as u32);
                        let x0 = -hw + 2.0 * hw * i as f32 / n as f32;
                        let x1 = -hw + 2.0 * hw * (i + 1) as f32 / n as f32;
                        let y0 = -hd + 2.0 * hd * j as f32 / n as f32;
                        let y1 = -hd + 2.0 * hd * (j + 1) as f32 / n as f32;
                        let p = [
                            local(x0, y0, f(i, j)),
                            local(x1, y0, f(i + 1, j)),
                            local(x1, y1, f(i + 1, j + 1)),
                            local(x0, y1, f(i, j + 1)),
                        ];
                        let uv = [
                            Vec2::new(x0, y0),
                            Vec2::new(x1, y0),
                            Vec2::new(x1, y1),
                            Vec2::new(x0, y1),
                        ];
                        let nrm = (p[1] - p[0]).cross(p[3] - p[0]).normalize_or_zero();
                        let nrm = if nrm.z < 0.0 { -nrm } else { nrm };
                        mb.quad_two_sided(p, uv, nrm, m, id);
                    }
                }
                // Twisted ends.
                for sx in [-1.0f32, 1.0] {
                    mb.cuboid(
                        local(sx * (hw + 0.15 * r), 0.0, 0.008),
                        [Vec3::X, Vec3::Y, Vec3::Z],
                        Vec3::new(0.15 * r, 0.3 * hd, 0.006),
                        m,
                        id,
                    );
                }
            } else {
                // Crumbs: a cluster of small brown bits.
                let n = 7 + (hash01(id, 8) * 6.0) as u32;
                for k in 0..n {
                    let shade = 0.35 + 0.3 * hash01(id, 100 + k);
                    let m = mats.get(&Look::new(
                        [shade, shade * 0.7, shade * 0.4],
                        [shade * 0.8, shade * 0.55, shade * 0.3],
                        Tex::Concrete,
                        0.005,
                    ));
                    let a = hash01(id, 120 + k) * std::f32::consts::TAU;
                    let rr = r * hash01(id, 140 + k).sqrt();
                    let sz = (0.006 + 0.01 * hash01(id, 160 + k)) * (r / 0.035).clamp(0.5, 2.0);
                    let yaw = hash01(id, 180 + k) * 3.0;
                    let (ys, yc) = yaw.sin_cos();
                    mb.cuboid(
                        local(rr * a.cos(), rr * a.sin(), 0.5 * sz),
                        [Vec3::new(yc, ys, 0.0), Vec3::new(-ys, yc, 0.0), Vec3::Z],
                        Vec3::new(sz, 0.7 * sz, 0.5 * sz),
                        m,
                        id,
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangulates_concave_l_shape() {
        let l = [
            Vec2::new(0.0, 0.0),
            Vec2::new(8.0, 0.0),
            Vec2::new(8.0, 5.0),
            Vec2::new(6.0, 5.0),
            Vec2::new(6.0, 2.0),
            Vec2::new(0.0, 2.0),
        ];
        let tris = triangulate(&l);
        assert_eq!(tris.len(), 4);
        let area: f32 = tris
            .iter()
            .map(|t| 0.5 * (l[t[1]] - l[t[0]]).perp_dot(l[t[2]] - l[t[0]]).abs())
            .sum();
        assert!((area - (16.0 + 6.0)).abs() < 1e-4);
    }
}
