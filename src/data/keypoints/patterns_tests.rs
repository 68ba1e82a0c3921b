//! Hand-computed cases for every input-mask pattern.

use super::*;
use ndarray::{array, Array4};

/// One 4x5 point mask with 255 at (row 1, col 1), frames with distinct pixel values.
fn inputs() -> (Array4<f32>, Array4<f32>, Array4<f32>) {
    let img1 = Array4::from_shape_fn((1, 3, 4, 5), |(_, c, y, x)| (c * 100 + y * 10 + x) as f32);
    let img2 = img1.mapv(|v| v + 1.0);
    let mut m = Array4::zeros((1, 1, 4, 5));
    m[[0, 0, 1, 1]] = 255.0;
    (img1, img2, m)
}

fn params(modal: MaskModal, channels: usize) -> PatternParams {
    PatternParams {
        modal,
        mask_channel: channels,
        mask_dilate: 3,
        kernel_size: 3,
        kernel_sigma: 1.0,
    }
}

/// The plus shape `ellipse(3)` stamps around (1, 1) in a 4x5 image.
fn plus_at_1_1() -> ndarray::Array2<f32> {
    array![
        [0., 1., 0., 0., 0.],
        [1., 1., 1., 0., 0.],
        [0., 1., 0., 0., 0.],
        [0., 0., 0., 0., 0.]
    ]
}

#[test]
fn ellipse_kernels_match_opencv() {
    // d = 5, r = c = 2: row 0 dx = round(2 sqrt(0)) = 0, row 1 dx = round(2 sqrt(3/4)) = 2.
    let k5 = array![
        [0., 0., 1., 0., 0.],
        [1., 1., 1., 1., 1.],
        [1., 1., 1., 1., 1.],
        [1., 1., 1., 1., 1.],
        [0., 0., 1., 0., 0.]
    ];
    assert_eq!(ellipse_kernel(5), k5);
    // d = 3: a plus. d = 31: row 1 has dx = round(15 sqrt(29/225)) = round(5.385) = 5, so 11
    // ones; the whole element has 729 ones (cv.getStructuringElement(...).sum()).
    assert_eq!(
        ellipse_kernel(3),
        array![[0., 1., 0.], [1., 1., 1.], [0., 1., 0.]]
    );
    let k31 = ellipse_kernel(31);
    assert_eq!(k31.row(1).sum(), 11.0);
    assert_eq!(k31.row(0).sum(), 1.0);
    assert_eq!(k31.sum(), 729.0);
}

#[test]
fn gaussian_kernel_is_the_official_one() {
    // size 3, sigma 1: samples at -3, 0, 3; weights 1 (centre), e^-4.5 (edges), e^-9 (corners).
    let k = gaussian_kernel(3, 1.0);
    let z = 1.0 + 4.0 * (-4.5f64).exp() + 4.0 * (-9.0f64).exp();
    assert!((f64::from(k[[1, 1]]) - 1.0 / z).abs() < 1e-7);
    assert!((f64::from(k[[0, 1]]) - (-4.5f64).exp() / z).abs() < 1e-7);
    assert!((f64::from(k[[2, 2]]) - (-9.0f64).exp() / z).abs() < 1e-7);
    // size 31, sigma 5: unit spacing, so neighbours differ by exp(1/50) around the centre.
    let k = gaussian_kernel(31, 5.0);
    let ratio = f64::from(k[[15, 15]] / k[[15, 16]]);
    assert!((ratio - (1.0f64 / 50.0).exp()).abs() < 1e-5);
    assert!((k.sum() - 1.0).abs() < 1e-5);
}

#[test]
fn point_pattern_repeats_and_fills_the_reference() {
    let (i1, i2, m) = inputs();
    let (m1, m2) = init_mask(&i1, &i2, &m, &params(MaskModal::Point, 3)).unwrap();
    assert_eq!(m1.shape(), &[1, 3, 4, 5]);
    for c in 0..3 {
        assert_eq!(m1.slice(s![0, c, .., ..]), m.slice(s![0, 0, .., ..]));
    }
    assert!(m2.iter().all(|&v| v == 255.0));
    let n = normalize(&m1);
    assert_eq!(n[[0, 2, 1, 1]], 1.0);
    assert_eq!(n[[0, 0, 0, 0]], -1.0);
    let (m1, m2) = init_mask(&i1, &i2, &m, &params(MaskModal::Point, 1)).unwrap();
    assert_eq!((m1.shape()[1], m2.shape()[1]), (1, 1));
}

#[test]
fn neighbor_e_is_the_binary_ellipse_dilation() {
    let (i1, i2, m) = inputs();
    let (m1, m2) = init_mask(&i1, &i2, &m, &params(MaskModal::NeighborE, 3)).unwrap();
    for c in 0..3 {
        assert_eq!(
            m1.slice(s![0, c, .., ..]),
            plus_at_1_1().mapv(|v| v * 255.0)
        );
    }
    assert!(m2.iter().all(|&v| v == 255.0));
}

#[test]
fn neighbor_g_scales_the_gaussian_splat_to_255() {
    // Point at (1, 1) of value 255, 3x3 kernel with sigma 1: the splat is 255 k; the maximum is
    // at the point, so the result is 255 at (1, 1), 255 e^-4.5 = 2.83279 at its 4-neighbours and
    // 255 e^-9 = 0.031470 at its diagonal neighbours, 0 elsewhere.
    let (i1, i2, m) = inputs();
    let (m1, _) = init_mask(&i1, &i2, &m, &params(MaskModal::NeighborG, 1)).unwrap();
    let p: ndarray::ArrayView2<f32> = m1.slice(s![0, 0, .., ..]);
    assert!((p[[1, 1]] - 255.0).abs() < 1e-4);
    assert!((p[[0, 1]] - 2.832_79).abs() < 1e-4, "{}", p[[0, 1]]);
    assert!((p[[2, 2]] - 0.031_470).abs() < 1e-5, "{}", p[[2, 2]]);
    assert_eq!(p[[3, 4]], 0.0);
    // The maximum is over the whole batch: a second image with two adjacent points has a larger
    // peak (255 (k_c + k_e)), so the lone point of image 0 now peaks below 255.
    let mut m2 = Array4::zeros((2, 1, 4, 5));
    m2.slice_mut(s![0..1, .., .., ..]).assign(&m);
    m2[[1, 0, 2, 2]] = 255.0;
    m2[[1, 0, 2, 3]] = 255.0;
    let i1b = ndarray::concatenate(Axis(0), &[i1.view(), i1.view()]).unwrap();
    let i2b = i1b.clone();
    let (g, _) = init_mask(&i1b, &i2b, &m2, &params(MaskModal::NeighborG, 1)).unwrap();
    let (kc, ke) = (1.0f32, (-4.5f32).exp());
    assert!((g[[1, 0, 2, 2]] - 255.0).abs() < 1e-3);
    assert!((g[[0, 0, 1, 1]] - 255.0 * kc / (kc + ke)).abs() < 1e-3);
    // No point in the batch: zeros (the official code would give NaN).
    let empty = Array4::zeros((1, 1, 4, 5));
    let (z, _) = init_mask(&i1, &i2, &empty, &params(MaskModal::NeighborG, 3)).unwrap();
    assert!(z.iter().all(|&v| v == 0.0));
}

#[test]
fn context_and_frame_patterns() {
    let (i1, i2, m) = inputs();
    let (m1, m2) = init_mask(&i1, &i2, &m, &params(MaskModal::Context, 1)).unwrap();
    let plus = plus_at_1_1();
    for c in 0..3 {
        let expect = &i1.slice(s![0, c, .., ..]) * &plus;
        assert_eq!(m1.slice(s![0, c, .., ..]), expect);
    }
    // E.g. channel 2 at (1, 2): 200 + 10 + 2 = 212 is inside; (3, 4) = 234 is masked out.
    assert_eq!((m1[[0, 2, 1, 2]], m1[[0, 2, 3, 4]]), (212.0, 0.0));
    assert_eq!(m2, i2);
    let (f1, f2) = init_mask(&i1, &i2, &m, &params(MaskModal::Frame, 3)).unwrap();
    assert_eq!((f1, f2), (i1, i2));
}

#[test]
fn bad_shapes_and_channels_are_errors() {
    let (i1, i2, m) = inputs();
    assert_eq!(
        init_mask(&i1, &i2, &m, &params(MaskModal::Point, 2)),
        Err(PatternError::Channels(2))
    );
    let wrong = Array4::zeros((1, 1, 4, 6));
    assert!(matches!(
        init_mask(&i1, &i2, &wrong, &params(MaskModal::Point, 3)),
        Err(PatternError::Shapes { .. })
    ));
    let even = PatternParams {
        mask_dilate: 4,
        ..params(MaskModal::NeighborE, 3)
    };
    assert_eq!(
        init_mask(&i1, &i2, &m, &even),
        Err(PatternError::KernelSize(4))
    );
}
