//! What the paper measures: average end-point error over all valid pixels ("Overall") and at
//! the key points of each detector ("ORB", "SIFT", "GF", "SiLK"), 1/3/5-px accuracy, KITTI's
//! Fl-all, and `L_c`, the distance between the feature centroids of key points and of random
//! points.
//!
//! Both aggregations of the official `evaluate.py` are kept: a per-pixel mean over the whole
//! split (every valid pixel of every pair weighs the same: Overall EPE of Chairs and Sintel,
//! KITTI's Fl-all) and a mean of per-image means (images with no selected pixel skipped:
//! key-point EPE everywhere, Overall EPE of KITTI). Key-point EPE is taken at the mask's
//! positive pixels of frame 1, valid pixels only.

use ndarray::{Array2, ArrayView2, ArrayView3, Axis};
use rand::seq::index::sample;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Running end-point-error statistics over a set of pixels.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct EpeStats {
    /// Number of pixels counted.
    pub count: u64,
    /// Sum of their end-point errors.
    pub sum: f64,
    /// Pixels with EPE < 1, < 3, < 5.
    pub within: [u64; 3],
    /// KITTI outliers: EPE > 3 px and > 5% of |gt|.
    pub outliers: u64,
    /// Images that had at least one selected pixel.
    pub images: u64,
    /// Sum over those images of their mean EPE.
    pub image_mean_sum: f64,
}

/// The finished figures of an [`EpeStats`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpeSummary {
    /// Average end-point error (px), per pixel over the split.
    pub epe: f64,
    /// Mean over images of each image's average EPE (the official key-point and KITTI figure).
    pub epe_image_mean: f64,
    /// Images counted in `epe_image_mean`.
    pub images: u64,
    /// Fraction of pixels with EPE < 1, 3, 5 px.
    pub px1: f64,
    /// See `px1`.
    pub px3: f64,
    /// See `px1`.
    pub px5: f64,
    /// KITTI Fl-all (%).
    pub fl_all: f64,
    /// Pixels counted.
    pub count: u64,
}

impl EpeStats {
    /// Adds the pixels of one pair where `select` is true: `pred`, `gt` are `[2, H, W]`.
    pub fn add(&mut self, pred: ArrayView3<f32>, gt: ArrayView3<f32>, select: ArrayView2<bool>) {
        assert_eq!(
            pred.shape(),
            gt.shape(),
            "EPE: prediction and ground truth differ in shape"
        );
        assert_eq!(
            &pred.shape()[1..],
            select.shape(),
            "EPE: selection differs in shape"
        );
        let (mut count, mut sum) = (0u64, 0.0f64);
        for ((y, x), &on) in select.indexed_iter() {
            if !on {
                continue;
            }
            let (du, dv) = (
                pred[[0, y, x]] - gt[[0, y, x]],
                pred[[1, y, x]] - gt[[1, y, x]],
            );
            let epe = ((du * du + dv * dv) as f64).sqrt();
            let mag = ((gt[[0, y, x]].powi(2) + gt[[1, y, x]].powi(2)) as f64).sqrt();
            count += 1;
            sum += epe;
            for (slot, limit) in self.within.iter_mut().zip([1.0, 3.0, 5.0]) {
                *slot += (epe < limit) as u64;
            }
            self.outliers += (epe > 3.0 && epe / mag.max(1e-12) > 0.05) as u64;
        }
        self.count += count;
        self.sum += sum;
        if count > 0 {
            self.images += 1;
            self.image_mean_sum += sum / count as f64;
        }
    }

    /// Merges another set of statistics (e.g. from a parallel worker).
    pub fn merge(&mut self, other: &EpeStats) {
        self.count += other.count;
        self.sum += other.sum;
        for (a, b) in self.within.iter_mut().zip(other.within) {
            *a += b;
        }
        self.outliers += other.outliers;
        self.images += other.images;
        self.image_mean_sum += other.image_mean_sum;
    }

    /// The averages; `None` if no pixel was counted.
    pub fn summary(&self) -> Option<EpeSummary> {
        (self.count > 0).then(|| {
            let n = self.count as f64;
            EpeSummary {
                epe: self.sum / n,
                epe_image_mean: self.image_mean_sum / self.images as f64,
                images: self.images,
                px1: self.within[0] as f64 / n,
                px3: self.within[1] as f64 / n,
                px5: self.within[2] as f64 / n,
                fl_all: 100.0 * self.outliers as f64 / n,
                count: self.count,
            }
        })
    }
}

/// Key-point EPE averaged over groups of `batch` consecutive pairs, as the official
/// `evaluate.py` averages over DataLoader batches: `aepe.view(-1)[mask1].mean()` pools the key
/// points of a batch's pairs into one mean, a batch without any (NaN) is skipped, and the
/// result is the mean over batches. A last, shorter batch counts as one too. `batch = 1` is the
/// mean of per-pair means ([`EpeSummary::epe_image_mean`]).
#[derive(Clone, Debug)]
pub struct BatchMean {
    batch: usize,
    pairs: usize,
    sum: f64,
    count: u64,
    means: f64,
    batches: u64,
}

impl BatchMean {
    /// Groups of `batch` pairs (at least 1).
    pub fn new(batch: usize) -> Self {
        BatchMean {
            batch: batch.max(1),
            pairs: 0,
            sum: 0.0,
            count: 0,
            means: 0.0,
            batches: 0,
        }
    }

    /// Adds one pair: the sum of its key points' EPE and their number (0 for none).
    pub fn push(&mut self, sum: f64, count: u64) {
        self.sum += sum;
        self.count += count;
        self.pairs += 1;
        if self.pairs == self.batch {
            self.close();
        }
    }

    fn close(&mut self) {
        if self.count > 0 {
            self.means += self.sum / self.count as f64;
            self.batches += 1;
        }
        (self.pairs, self.sum, self.count) = (0, 0.0, 0);
    }

    /// The mean over batches with key points; `None` without any.
    pub fn finish(mut self) -> Option<f64> {
        if self.pairs > 0 {
            self.close();
        }
        (self.batches > 0).then(|| self.means / self.batches as f64)
    }
}

/// The pixels that count for key-point EPE: valid and positive in frame 1's mask (`[H, W]`).
///
/// Key-point EPE of one pair: the mask of frame 1 (255 at each key point, as
/// [`points_to_mask`](crate::data::keypoints::mask::points_to_mask) writes it) selects the
/// pixels, and [`EpeStats`] averages the end-point error there; the Overall figure selects
/// every valid pixel.
///
/// ```
/// use focusflow::eval::metrics::{keypoint_selection, EpeStats};
/// use ndarray::{Array2, Array3};
///
/// let (h, w) = (8, 12);
/// let gt = Array3::<f32>::from_elem((2, h, w), 1.0);
/// // The prediction is off by (3, 4) px at (x 2, y 5) and exact elsewhere.
/// let mut pred = gt.clone();
/// pred[[0, 5, 2]] += 3.0;
/// pred[[1, 5, 2]] += 4.0;
/// // Two key points: the wrong pixel and an exact one.
/// let mut mask = Array2::<f32>::zeros((h, w));
/// mask[[5, 2]] = 255.0;
/// mask[[1, 7]] = 255.0;
/// let valid = Array2::from_elem((h, w), true);
///
/// let mut keypoints = EpeStats::default();
/// keypoints.add(pred.view(), gt.view(), keypoint_selection(valid.view(), mask.view()).view());
/// let mut overall = EpeStats::default();
/// overall.add(pred.view(), gt.view(), valid.view());
///
/// let kp = keypoints.summary().unwrap();
/// assert_eq!((kp.count, kp.epe), (2, 2.5)); // (5 + 0) / 2
/// assert_eq!(kp.px1, 0.5);
/// let all = overall.summary().unwrap();
/// assert_eq!(all.count, (h * w) as u64);
/// assert!((all.epe - 5.0 / 96.0).abs() < 1e-12);
/// ```
pub fn keypoint_selection(valid: ArrayView2<bool>, mask: ArrayView2<f32>) -> Array2<bool> {
    ndarray::Zip::from(valid)
        .and(mask)
        .map_collect(|&v, &m| v && m > 0.0)
}

/// `L_c` of one feature map and what a PCA scatter plot of it needs.
#[derive(Clone, Debug, Serialize)]
pub struct CentroidDistance {
    /// `|centroid(key-point features) - centroid(random-point features)|_2`.
    pub distance: f64,
    /// Key points used (at feature resolution, duplicates removed).
    pub points: usize,
    /// 2-D PCA projections of the key-point features.
    pub keypoints_2d: Vec<[f64; 2]>,
    /// 2-D PCA projections of the random-point features.
    pub random_2d: Vec<[f64; 2]>,
}

/// `L_c` (paper Fig. 1, Table "Sintel and KITTI"): features `[C, h, w]` at 1/8 resolution, the
/// key-point mask of frame 1 at full resolution `[H, W]`. Each key point `(x, y)` maps to the
/// feature cell `(x * w / W, y * h / H)` (floor); as many random cells (seeded, without
/// replacement, anywhere in the map) are drawn. Returns `None` without key points.
pub fn centroid_distance(
    features: ArrayView3<f32>,
    mask: ArrayView2<f32>,
    seed: u64,
) -> Option<CentroidDistance> {
    let (c, h, w) = features.dim();
    let (mh, mw) = mask.dim();
    let mut cells: Vec<usize> = mask
        .indexed_iter()
        .filter(|(_, &m)| m > 0.0)
        .map(|((y, x), _)| (y * h / mh) * w + x * w / mw)
        .collect();
    cells.sort_unstable();
    cells.dedup();
    if cells.is_empty() {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let random: Vec<usize> = sample(&mut rng, h * w, cells.len().min(h * w)).into_vec();
    let flat = features
        .to_shape((c, h * w))
        .expect("features are [C, h, w]");
    let gather = |idx: &[usize]| -> Array2<f64> {
        Array2::from_shape_fn((idx.len(), c), |(i, k)| flat[[k, idx[i]]] as f64)
    };
    let (kp, rnd) = (gather(&cells), gather(&random));
    let centroid = |m: &Array2<f64>| m.mean_axis(Axis(0)).expect("non-empty");
    let distance = (&centroid(&kp) - &centroid(&rnd))
        .mapv(|d| d * d)
        .sum()
        .sqrt();
    let (keypoints_2d, random_2d) = pca_2d(&kp, &rnd);
    Some(CentroidDistance {
        distance,
        points: cells.len(),
        keypoints_2d,
        random_2d,
    })
}

/// Projects both point sets onto the two leading principal axes of their union (power
/// iteration with deflation on the covariance matrix; deterministic).
fn pca_2d(a: &Array2<f64>, b: &Array2<f64>) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
    let all = ndarray::concatenate(Axis(0), &[a.view(), b.view()]).expect("same width");
    let mean = all.mean_axis(Axis(0)).expect("non-empty");
    let centred = &all - &mean;
    let cov = centred.t().dot(&centred) / (all.nrows().max(2) - 1) as f64;
    let mut axes: Vec<ndarray::Array1<f64>> = Vec::new();
    let mut m = cov;
    for _ in 0..2 {
        let mut v = ndarray::Array1::from_shape_fn(m.nrows(), |i| 1.0 + i as f64 * 1e-3);
        for _ in 0..200 {
            let next = m.dot(&v);
            let norm = next.dot(&next).sqrt();
            if norm < 1e-300 {
                break;
            }
            v = next / norm;
        }
        let lambda = v.dot(&m.dot(&v));
        let outer = v
            .view()
            .insert_axis(Axis(1))
            .dot(&v.view().insert_axis(Axis(0)));
        m = &m - &(outer * lambda);
        axes.push(v);
    }
    let project = |x: &Array2<f64>| -> Vec<[f64; 2]> {
        (x - &mean)
            .rows()
            .into_iter()
            .map(|r| [r.dot(&axes[0]), r.dot(&axes[1])])
            .collect()
    };
    (project(a), project(b))
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::{Array2, Array3};

    #[test]
    fn epe_counts_only_selected_pixels() {
        let gt = Array3::<f32>::zeros((2, 2, 2));
        let mut pred = Array3::<f32>::zeros((2, 2, 2));
        pred[[0, 0, 0]] = 3.0;
        pred[[1, 0, 0]] = 4.0; // EPE 5 at (0, 0)
        pred[[0, 1, 1]] = 0.5; // EPE 0.5 at (1, 1)
        let mut select = Array2::from_elem((2, 2), true);
        select[[0, 1]] = false;
        let mut s = EpeStats::default();
        s.add(pred.view(), gt.view(), select.view());
        let r = s.summary().unwrap();
        assert_eq!(r.count, 3);
        assert!((r.epe - 5.5 / 3.0).abs() < 1e-12);
        assert!((r.px1 - 2.0 / 3.0).abs() < 1e-12);
        assert!((r.px5 - 2.0 / 3.0).abs() < 1e-12); // 5 is not < 5
        assert!((r.fl_all - 100.0 / 3.0).abs() < 1e-9);
    }

    #[test]
    fn batch_mean_pools_key_points_inside_a_batch() {
        // pairs: one key point at EPE 10, nine at EPE 0, none, two at EPE 3 each
        let pairs = [(10.0, 1), (0.0, 9), (0.0, 0), (6.0, 2)];
        let mean = |batch| {
            let mut b = BatchMean::new(batch);
            for (sum, n) in pairs {
                b.push(sum, n);
            }
            b.finish().unwrap()
        };
        // per pair: (10 + 0 + 3) / 3, the empty pair skipped
        assert!((mean(1) - 13.0 / 3.0).abs() < 1e-12);
        // batches of 2: (10 / 10 + 6 / 2) / 2
        assert!((mean(2) - 2.0).abs() < 1e-12);
        // one batch of 4: 16 / 12
        assert!((mean(4) - 16.0 / 12.0).abs() < 1e-12);
        // a last short batch counts: batches of 3 are (10 / 10) and (6 / 2)
        assert!((mean(3) - 2.0).abs() < 1e-12);
        assert_eq!(BatchMean::new(4).finish(), None);
    }

    #[test]
    fn aggregation_per_pixel_and_per_image() {
        let gt = Array3::<f32>::zeros((2, 1, 2));
        let a = Array3::<f32>::from_shape_vec((2, 1, 2), vec![1.0, 1.0, 0.0, 0.0]).unwrap();
        let b = Array3::<f32>::from_shape_vec((2, 1, 2), vec![4.0, 0.0, 0.0, 0.0]).unwrap();
        let mut s = EpeStats::default();
        s.add(a.view(), gt.view(), Array2::from_elem((1, 2), true).view());
        let mut one = Array2::from_elem((1, 2), false);
        one[[0, 0]] = true;
        s.add(b.view(), gt.view(), one.view());
        // (1 + 1 + 4) / 3 pixels; the mean of the per-image means is (1 + 4) / 2
        let r = s.summary().unwrap();
        assert!((r.epe - 2.0).abs() < 1e-12);
        assert!((r.epe_image_mean - 2.5).abs() < 1e-12);
        assert_eq!(r.images, 2);
        // an image with no selected pixel does not count as an image
        s.add(b.view(), gt.view(), Array2::from_elem((1, 2), false).view());
        assert_eq!(s.summary().unwrap().images, 2);
    }

    #[test]
    fn keypoint_selection_needs_valid_and_positive() {
        let valid = Array2::from_shape_vec((1, 3), vec![true, false, true]).unwrap();
        let mask = Array2::from_shape_vec((1, 3), vec![255.0, 255.0, 0.0]).unwrap();
        let s = keypoint_selection(valid.view(), mask.view());
        assert_eq!(s.into_raw_vec_and_offset().0, vec![true, false, false]);
    }

    #[test]
    fn centroid_distance_separates_distinct_features() {
        // channel 0 is 10 at the key-point cells and 0 elsewhere: the key-point centroid is
        // (10, 0); random cells average lower, so L_c is large and positive.
        let mut f = Array3::<f32>::zeros((2, 4, 4));
        let mut mask = Array2::<f32>::zeros((32, 32));
        for (y, x) in [(1, 1), (2, 3)] {
            f[[0, y, x]] = 10.0;
            mask[[y * 8 + 3, x * 8 + 5]] = 255.0;
        }
        let r = centroid_distance(f.view(), mask.view(), 7).unwrap();
        assert_eq!(r.points, 2);
        assert!(r.distance >= 5.0 - 1e-9, "{}", r.distance);
        assert_eq!(r.keypoints_2d.len(), 2);
        assert_eq!(r.random_2d.len(), 2);
        // identical features everywhere give L_c = 0
        let flat = Array3::<f32>::from_elem((2, 4, 4), 1.5);
        let r0 = centroid_distance(flat.view(), mask.view(), 7).unwrap();
        assert!(r0.distance.abs() < 1e-12);
        assert!(centroid_distance(flat.view(), Array2::zeros((32, 32)).view(), 7).is_none());
    }
}
