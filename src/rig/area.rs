//! The tracking area: a simple polygon on the floor, in world metres.

use glam::DVec2;

/// A simple polygon on the floor (z = 0), vertices counter-clockwise.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackingArea {
    vertices_m: Vec<DVec2>,
}

impl TrackingArea {
    /// An axis-aligned rectangle.
    pub fn rectangle(min_m: DVec2, max_m: DVec2) -> Self {
        TrackingArea {
            vertices_m: vec![
                min_m,
                DVec2::new(max_m.x, min_m.y),
                max_m,
                DVec2::new(min_m.x, max_m.y),
            ],
        }
    }

    /// A polygon; needs at least 3 finite vertices and a non-zero area. Clockwise input is
    /// reversed so that the stored order is counter-clockwise.
    pub fn polygon(mut vertices_m: Vec<DVec2>) -> Result<Self, String> {
        if vertices_m.len() < 3 {
            return Err(format!(
                "needs at least 3 vertices, got {}",
                vertices_m.len()
            ));
        }
        if vertices_m.iter().any(|v| !v.is_finite()) {
            return Err("has a vertex that is not a finite number".into());
        }
        let area = signed_area(&vertices_m);
        if area.abs() < 1e-9 {
            return Err("has zero area".into());
        }
        if area < 0.0 {
            vertices_m.reverse();
        }
        Ok(TrackingArea { vertices_m })
    }

    pub fn vertices_m(&self) -> &[DVec2] {
        &self.vertices_m
    }

    /// The vertices as `[x, y]` pairs, as the link and the GUI send them.
    pub fn vertex_pairs_m(&self) -> Vec<[f64; 2]> {
        self.vertices_m.iter().map(|v| v.to_array()).collect()
    }

    /// Floor area in square metres.
    pub fn area_m2(&self) -> f64 {
        signed_area(&self.vertices_m)
    }

    /// Whether a floor point lies inside the polygon (even-odd rule; points exactly on an
    /// edge may go either way).
    pub fn contains(&self, p: DVec2) -> bool {
        let mut inside = false;
        let n = self.vertices_m.len();
        for i in 0..n {
            let a = self.vertices_m[i];
            let b = self.vertices_m[(i + 1) % n];
            if (a.y > p.y) != (b.y > p.y) {
                let x_cross = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
                if p.x < x_cross {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Axis-aligned bounds `(min, max)`.
    pub fn bounds_m(&self) -> (DVec2, DVec2) {
        let mut min = DVec2::splat(f64::INFINITY);
        let mut max = DVec2::splat(f64::NEG_INFINITY);
        for v in &self.vertices_m {
            min = min.min(*v);
            max = max.max(*v);
        }
        (min, max)
    }

    /// The mean of the vertices.
    pub fn centre_m(&self) -> DVec2 {
        self.vertices_m.iter().copied().sum::<DVec2>() / self.vertices_m.len() as f64
    }
}

fn signed_area(v: &[DVec2]) -> f64 {
    let n = v.len();
    (0..n).map(|i| v[i].perp_dot(v[(i + 1) % n])).sum::<f64>() / 2.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rectangle_contains_its_inside_only() {
        let a = TrackingArea::rectangle(DVec2::new(-3.0, -3.0), DVec2::new(3.0, 3.0));
        assert!(a.contains(DVec2::new(0.0, 0.0)));
        assert!(a.contains(DVec2::new(2.9, -2.9)));
        assert!(!a.contains(DVec2::new(3.1, 0.0)));
        assert!((a.area_m2() - 36.0).abs() < 1e-12);
    }

    #[test]
    fn clockwise_polygon_is_reversed_and_concave_works() {
        let l = vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(0.0, 2.0),
            DVec2::new(1.0, 2.0),
            DVec2::new(1.0, 1.0),
            DVec2::new(2.0, 1.0),
            DVec2::new(2.0, 0.0),
        ];
        let a = TrackingArea::polygon(l).unwrap();
        assert!(a.area_m2() > 0.0);
        assert!(a.contains(DVec2::new(0.5, 1.5)));
        assert!(!a.contains(DVec2::new(1.5, 1.5)));
    }

    #[test]
    fn degenerate_polygons_are_rejected() {
        assert!(TrackingArea::polygon(vec![DVec2::ZERO, DVec2::X]).is_err());
        assert!(TrackingArea::polygon(vec![DVec2::ZERO, DVec2::X, DVec2::X * 2.0]).is_err());
        assert!(
            TrackingArea::polygon(vec![DVec2::ZERO, DVec2::X, DVec2::new(f64::NAN, 1.0)]).is_err()
        );
    }
}
