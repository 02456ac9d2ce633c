//! Scalar fields on a regular grid over the ground plane (world `x`, `z`), bilinearly interpolated.

#[derive(Clone, Debug)]
pub(crate) struct Grid {
    x0: f64,
    z0: f64,
    cell: f64,
    nx: usize,
    nz: usize,
    pub(crate) data: Vec<f32>,
}

impl Grid {
    /// A grid covering `[x0, x1] × [z0, z1]` with vertices every `cell` metres, filled with `value`.
    pub(crate) fn new(x0: f64, x1: f64, z0: f64, z1: f64, cell: f64, value: f32) -> Self {
        let nx = ((x1 - x0) / cell).ceil() as usize + 2;
        let nz = ((z1 - z0) / cell).ceil() as usize + 2;
        Self { x0, z0, cell, nx, nz, data: vec![value; nx * nz] }
    }

    pub(crate) fn dims(&self) -> (usize, usize) {
        (self.nx, self.nz)
    }

    pub(crate) fn cell(&self) -> f64 {
        self.cell
    }

    /// World position of vertex `(i, j)`.
    pub(crate) fn position(&self, i: usize, j: usize) -> (f64, f64) {
        (self.x0 + i as f64 * self.cell, self.z0 + j as f64 * self.cell)
    }

    /// The vertex index range whose positions fall within `[x - r, x + r] × [z - r, z + r]`.
    pub(crate) fn window(&self, x: f64, z: f64, r: f64) -> (std::ops::Range<usize>, std::ops::Range<usize>) {
        let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n);
        let i0 = clamp(((x - r - self.x0) / self.cell).floor(), self.nx);
        let i1 = clamp(((x + r - self.x0) / self.cell).ceil() + 1.0, self.nx);
        let j0 = clamp(((z - r - self.z0) / self.cell).floor(), self.nz);
        let j1 = clamp(((z + r - self.z0) / self.cell).ceil() + 1.0, self.nz);
        (i0..i1, j0..j1)
    }

    pub(crate) fn at(&self, i: usize, j: usize) -> f32 {
        self.data[j * self.nx + i]
    }

    pub(crate) fn set(&mut self, i: usize, j: usize, v: f32) {
        self.data[j * self.nx + i] = v;
    }

    /// Bilinear value at a world position; outside the grid, `outside`.
    pub(crate) fn sample(&self, x: f64, z: f64, outside: f32) -> f32 {
        match self.weights(x, z) {
            Some((row, tx, tz)) => self.blend(row, tx, tz),
            None => outside,
        }
    }

    /// Bilinear values of two grids laid out alike (`self` and `other`) at one position, sharing
    /// the interpolation weights; outside, the `outside` pair.
    pub(crate) fn sample_pair(&self, other: &Grid, x: f64, z: f64, outside: (f32, f32)) -> (f32, f32) {
        debug_assert_eq!((self.nx, self.nz), (other.nx, other.nz));
        match self.weights(x, z) {
            Some((row, tx, tz)) => (self.blend(row, tx, tz), other.blend(row, tx, tz)),
            None => outside,
        }
    }

    fn weights(&self, x: f64, z: f64) -> Option<(usize, f32, f32)> {
        let gx = (x - self.x0) / self.cell;
        let gz = (z - self.z0) / self.cell;
        if !(gx >= 0.0 && gz >= 0.0) {
            return None;
        }
        let (i, j) = (gx as usize, gz as usize);
        if i + 1 >= self.nx || j + 1 >= self.nz {
            return None;
        }
        Some((j * self.nx + i, (gx - i as f64) as f32, (gz - j as f64) as f32))
    }

    fn blend(&self, row: usize, tx: f32, tz: f32) -> f32 {
        let (a, b) = (self.data[row], self.data[row + 1]);
        let (c, d) = (self.data[row + self.nx], self.data[row + self.nx + 1]);
        let top = a + (b - a) * tx;
        let bottom = c + (d - c) * tx;
        top + (bottom - top) * tz
    }
}
