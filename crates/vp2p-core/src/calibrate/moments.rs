//! What the calibration score sums: a frame's samples for one guess ([`Samples`], a structure
//! of arrays) and the weighted moments of their depth-edge weights against the image edge
//! field ([`Moments`]), from which the correlation follows.

/// The samples of one frame for one guess, as a structure of arrays (the LiDAR frame's
/// coordinates, the depth-edge weight, the sampling weight).
#[derive(Clone, Debug, Default)]
pub struct Samples {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
    pub edge: Vec<f32>,
    pub weight: Vec<f32>,
}

impl Samples {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    pub fn push(&mut self, p: [f32; 3], edge: f32, weight: f32) {
        self.x.push(p[0]);
        self.y.push(p[1]);
        self.z.push(p[2]);
        self.edge.push(edge);
        self.weight.push(weight);
    }

    /// Sample `i`'s point.
    pub fn point(&self, i: usize) -> [f32; 3] {
        [self.x[i], self.y[i], self.z[i]]
    }

    /// Every `k`-th sample, from the first (all of them for `k` of 0 or 1).
    pub fn every(&self, k: usize) -> Self {
        let mut out = Self::default();
        for i in (0..self.len()).step_by(k.max(1)) {
            out.push(self.point(i), self.edge[i], self.weight[i]);
        }
        out
    }
}

/// Weighted sums of one frame's in-view samples, from which the correlation follows.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Moments {
    pub w: f64,
    pub e: f64,
    pub d: f64,
    pub ee: f64,
    pub dd: f64,
    pub ed: f64,
    /// Samples in view.
    pub count: usize,
}

impl Moments {
    /// One in-view sample of weight `w`, depth-edge weight `e` and field value `d`.
    pub fn add_sample(&mut self, w: f64, e: f64, d: f64) {
        self.w += w;
        self.e += w * e;
        self.d += w * d;
        self.ee += w * e * e;
        self.dd += w * d * d;
        self.ed += w * e * d;
        self.count += 1;
    }

    pub fn add(&mut self, o: &Moments) {
        self.w += o.w;
        self.e += o.e;
        self.d += o.d;
        self.ee += o.ee;
        self.dd += o.dd;
        self.ed += o.ed;
        self.count += o.count;
    }

    /// The weighted Pearson correlation; 0 when either side does not vary.
    pub fn correlation(&self) -> f64 {
        if self.w <= 0.0 {
            return 0.0;
        }
        let cov = self.ed / self.w - (self.e / self.w) * (self.d / self.w);
        let ve = self.ee / self.w - (self.e / self.w).powi(2);
        let vd = self.dd / self.w - (self.d / self.w).powi(2);
        if ve <= 1e-12 || vd <= 1e-12 {
            return 0.0;
        }
        cov / (ve * vd).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kth_sample_keeps_the_first_and_each_kth_after_it() {
        let mut s = Samples::default();
        for i in 0..10 {
            s.push([i as f32, 0.0, 1.0], i as f32 / 10.0, 1.0);
        }
        let t = s.every(3);
        assert_eq!(t.x, vec![0.0, 3.0, 6.0, 9.0]);
        assert_eq!(t.edge, vec![0.0, 0.3, 0.6, 0.9]);
        assert_eq!(s.every(0).len(), 10);
        assert_eq!(s.every(1).len(), 10);
    }
}
