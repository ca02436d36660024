//! Small 2D geometry helpers for validation and placement (floor plane, metres).

use glam::Vec2;

/// Twice the signed area; positive for counter-clockwise polygons.
pub fn signed_area2(poly: &[Vec2]) -> f32 {
    let n = poly.len();
    (0..n)
        .map(|i| {
            let a = poly[i];
            let b = poly[(i + 1) % n];
            a.x * b.y - b.x * a.y
        })
        .sum()
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: Vec2, poly: &[Vec2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}

/// Distance from `p` to the segment `a`-`b`.
pub fn distance_to_segment(p: Vec2, a: Vec2, b: Vec2) -> f32 {
    let ab = b - a;
    let len2 = ab.length_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(ab) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + ab * t).distance(p)
}

/// Distance from `p` to a polygon's boundary.
pub fn distance_to_boundary(p: Vec2, poly: &[Vec2]) -> f32 {
    let n = poly.len();
    (0..n)
        .map(|i| distance_to_segment(p, poly[i], poly[(i + 1) % n]))
        .fold(f32::INFINITY, f32::min)
}

/// An oriented rectangle on the floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrientedRect {
    pub center: Vec2,
    /// Unit vector of the rectangle's local x axis.
    pub axis_x: Vec2,
    pub half_extents: Vec2,
}

impl OrientedRect {
    pub fn new(center: Vec2, yaw_rad: f32, half_extents: Vec2) -> Self {
        Self {
            center,
            axis_x: Vec2::from_angle(yaw_rad),
            half_extents,
        }
    }

    /// Signed distance from `p` to the rectangle (negative inside).
    pub fn signed_distance(&self, p: Vec2) -> f32 {
        let d = p - self.center;
        let axis_y = self.axis_x.perp();
        let local = Vec2::new(d.dot(self.axis_x), d.dot(axis_y));
        let q = local.abs() - self.half_extents;
        q.max(Vec2::ZERO).length() + q.x.max(q.y).min(0.0)
    }

    /// The point of the rectangle (boundary or inside) nearest to `p`.
    pub fn closest_point(&self, p: Vec2) -> Vec2 {
        let d = p - self.center;
        let axis_y = self.axis_x.perp();
        let local = Vec2::new(d.dot(self.axis_x), d.dot(axis_y)).clamp(-self.half_extents, self.half_extents);
        self.center + self.axis_x * local.x + axis_y * local.y
    }

    pub fn corners(&self) -> [Vec2; 4] {
        let ax = self.axis_x * self.half_extents.x;
        let ay = self.axis_x.perp() * self.half_extents.y;
        [
            self.center - ax - ay,
            self.center + ax - ay,
            self.center + ax + ay,
            self.center - ax + ay,
        ]
    }
}

/// A floor footprint: something the robot cannot drive through.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Footprint {
    Rect(OrientedRect),
    Circle { center: Vec2, radius: f32 },
}

impl Footprint {
    pub fn signed_distance(&self, p: Vec2) -> f32 {
        match self {
            Footprint::Rect(r) => r.signed_distance(p),
            Footprint::Circle { center, radius } => center.distance(p) - radius,
        }
    }
}

/// The first pair of non-adjacent edges of a closed polygon that cross or
/// touch (edge `i` runs from vertex `i` to `i + 1`), if any.
pub fn first_crossing(poly: &[Vec2]) -> Option<(usize, usize)> {
    let n = poly.len();
    let cross = |o: Vec2, a: Vec2, b: Vec2| (a - o).perp_dot(b - o);
    let meets = |a: Vec2, b: Vec2, c: Vec2, d: Vec2| {
        let (d1, d2) = (cross(c, d, a), cross(c, d, b));
        let (d3, d4) = (cross(a, b, c), cross(a, b, d));
        (d1 * d2 <= 0.0) && (d3 * d4 <= 0.0) && !(d1 == 0.0 && d2 == 0.0 && d3 == 0.0 && d4 == 0.0)
    };
    for i in 0..n {
        for j in i + 2..n {
            if i == 0 && j == n - 1 {
                continue;
            }
            if meets(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]) {
                return Some((i, j));
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bow_tie_crosses_itself_and_a_square_or_an_l_does_not() {
        let v = |p: &[[f32; 2]]| p.iter().map(|q| Vec2::from(*q)).collect::<Vec<_>>();
        assert_eq!(first_crossing(&v(&[[0., 0.], [1., 0.], [1., 1.], [0., 1.]])), None);
        assert_eq!(
            first_crossing(&v(&[[0., 0.], [4., 0.], [4., 1.], [1., 1.], [1., 3.], [0., 3.]])),
            None
        );
        assert_eq!(
            first_crossing(&v(&[[0., 0.], [1., 1.], [1., 0.], [0., 1.]])),
            Some((0, 2))
        );
    }

    #[test]
    fn polygon_tests() {
        let sq = [
            Vec2::new(0.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(2.0, 2.0),
            Vec2::new(0.0, 2.0),
        ];
        assert!(signed_area2(&sq) > 0.0);
        assert!(point_in_polygon(Vec2::new(1.0, 1.0), &sq));
        assert!(!point_in_polygon(Vec2::new(3.0, 1.0), &sq));
        assert!((distance_to_boundary(Vec2::new(1.0, 0.5), &sq) - 0.5).abs() < 1e-6);
    }

    #[test]
    fn rect_distance() {
        let r = OrientedRect::new(Vec2::ZERO, std::f32::consts::FRAC_PI_2, Vec2::new(1.0, 0.5));
        // Rotated 90 degrees: long side along y.
        assert!((r.signed_distance(Vec2::new(0.0, 1.5)) - 0.5).abs() < 1e-5);
        assert!((r.signed_distance(Vec2::new(1.0, 0.0)) - 0.5).abs() < 1e-5);
        assert!(r.signed_distance(Vec2::ZERO) < 0.0);
    }
}
