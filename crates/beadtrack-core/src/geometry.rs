//! Pixel geometry: points and oriented rectangles with the thesis's vertex order.

use serde::{Deserialize, Serialize};

/// A point in pixel coordinates (`x` = column, `y` = row, `y` down).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "[f64; 2]", into = "[f64; 2]")]
pub struct Point2 {
    /// Column coordinate.
    pub x: f64,
    /// Row coordinate.
    pub y: f64,
}

impl From<[f64; 2]> for Point2 {
    fn from([x, y]: [f64; 2]) -> Self {
        Point2 { x, y }
    }
}
impl From<Point2> for [f64; 2] {
    fn from(p: Point2) -> Self {
        [p.x, p.y]
    }
}

// Named vector helpers rather than operator overloads keep call sites explicit.
#[allow(clippy::should_implement_trait)]
impl Point2 {
    /// A point.
    pub const fn new(x: f64, y: f64) -> Self {
        Point2 { x, y }
    }
    /// Vector difference `self - o`.
    pub fn sub(self, o: Point2) -> Point2 {
        Point2::new(self.x - o.x, self.y - o.y)
    }
    /// Vector sum.
    pub fn add(self, o: Point2) -> Point2 {
        Point2::new(self.x + o.x, self.y + o.y)
    }
    /// Scaled by `k`.
    pub fn scale(self, k: f64) -> Point2 {
        Point2::new(self.x * k, self.y * k)
    }
    /// Dot product.
    pub fn dot(self, o: Point2) -> f64 {
        self.x * o.x + self.y * o.y
    }
    /// z-component of the cross product.
    pub fn cross(self, o: Point2) -> f64 {
        self.x * o.y - self.y * o.x
    }
    /// Euclidean length.
    pub fn norm(self) -> f64 {
        self.x.hypot(self.y)
    }
    /// Distance to another point.
    pub fn distance(self, o: Point2) -> f64 {
        self.sub(o).norm()
    }
    /// The midpoint of two points.
    pub fn midpoint(self, o: Point2) -> Point2 {
        Point2::new(0.5 * (self.x + o.x), 0.5 * (self.y + o.y))
    }
}

/// A rectangle with its four vertices in the order of thesis section 4.2.2:
/// 1-2 is one short side, 3-4 the other, and 1→2→3→4 goes round the rectangle
/// (1-3 and 2-4 are the diagonals).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OrientedRect {
    /// Vertices 1, 2, 3, 4.
    pub vertices: [Point2; 4],
}

impl OrientedRect {
    /// Centre (intersection of the diagonals).
    pub fn center(&self) -> Point2 {
        self.vertices[0].midpoint(self.vertices[2])
    }
    /// Length of side 1-2 (a short side once ordered).
    pub fn side_12(&self) -> f64 {
        self.vertices[0].distance(self.vertices[1])
    }
    /// Length of side 2-3 (a long side once ordered).
    pub fn side_23(&self) -> f64 {
        self.vertices[1].distance(self.vertices[2])
    }
    /// The longer side length (the detected bead length).
    pub fn length(&self) -> f64 {
        self.side_12().max(self.side_23())
    }
    /// The shorter side length (the detected bead width).
    pub fn width(&self) -> f64 {
        self.side_12().min(self.side_23())
    }
    /// Area.
    pub fn area(&self) -> f64 {
        self.side_12() * self.side_23()
    }
    /// Midpoint of side 1-2 (the thesis's target, section 4.2.3).
    pub fn mid_12(&self) -> Point2 {
        self.vertices[0].midpoint(self.vertices[1])
    }
    /// Midpoint of side 3-4.
    pub fn mid_34(&self) -> Point2 {
        self.vertices[2].midpoint(self.vertices[3])
    }
    /// The same rectangle with the short sides swapped: 1-2 becomes the old 3-4
    /// and the walk still goes round (the red-zone swap of section 4.2.3).
    pub fn swapped(&self) -> OrientedRect {
        let [p1, p2, p3, p4] = self.vertices;
        OrientedRect { vertices: [p3, p4, p1, p2] }
    }
    /// The rectangle translated by `d`.
    pub fn translated(&self, d: Point2) -> OrientedRect {
        OrientedRect { vertices: self.vertices.map(|p| p.add(d)) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn swapping_keeps_the_walk_round_the_rectangle() {
        let r = OrientedRect {
            vertices: [Point2::new(0.0, 0.0), Point2::new(0.0, 2.0), Point2::new(10.0, 2.0), Point2::new(10.0, 0.0)],
        };
        let s = r.swapped();
        assert_eq!(s.mid_12(), r.mid_34());
        assert_eq!(s.side_12(), r.side_12());
        assert_eq!(s.area(), r.area());
        assert_eq!(s.center(), r.center());
        assert_eq!(r.length(), 10.0);
        assert_eq!(r.width(), 2.0);
    }

    #[test]
    fn point_serialises_as_pair() {
        let s = serde_json::to_string(&Point2::new(1.5, -2.0)).unwrap();
        assert_eq!(s, "[1.5,-2.0]");
    }
}
