//! Tests of the synthetic FlyingChairs generator (a child module of `synthetic`).

use super::*;

#[test]
fn flow_points_to_the_same_colour_where_the_layer_stays_visible() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for _ in 0..4 {
        let scene = Scene::random(48, 64, &mut rng);
        let (mut same_layer, mut matched) = (0, 0);
        for y in 0..48 {
            for x in 0..64 {
                let (l1, c1, moved) = scene.frame1_at([x as f32, y as f32]);
                let (l2, c2) = scene.frame2_at(moved);
                if l1 == l2 {
                    same_layer += 1;
                    matched += c1.iter().zip(c2).all(|(a, b)| (a - b).abs() < 1.0) as usize;
                }
            }
        }
        assert!(same_layer > 48 * 64 / 2, "{same_layer}");
        // Hard pattern edges may flip under float round-off of M^-1(M(p)); nothing else may.
        assert!(
            matched as f64 > 0.995 * same_layer as f64,
            "{matched} of {same_layer}"
        );
    }
}

#[test]
fn displacements_span_a_few_pixels_to_fifteen_percent_of_the_width() {
    let (h, w) = (96, 128);
    let mut maxima = Vec::new();
    for i in 0..12 {
        let (_, _, flow) = synth_pair(h, w, 4, i);
        let mag = |y, x| f32::hypot(flow[[y, x, 0]], flow[[y, x, 1]]);
        let max = (0..h)
            .flat_map(|y| (0..w).map(move |x| (y, x)))
            .map(|(y, x)| mag(y, x))
            .fold(0f32, f32::max);
        maxima.push(max);
    }
    let top = maxima.iter().cloned().fold(0f32, f32::max);
    let low = maxima.iter().cloned().fold(f32::MAX, f32::min);
    assert!(
        top > 0.12 * w as f32 && top < 0.45 * w as f32,
        "largest displacement {top}"
    );
    assert!(low > 2.0, "every pair has a moving object: {maxima:?}");
}

#[test]
fn pairs_are_deterministic_and_distinct() {
    assert_eq!(synth_pair(20, 24, 1, 3), synth_pair(20, 24, 1, 3));
    assert_ne!(synth_pair(20, 24, 1, 3).0, synth_pair(20, 24, 1, 4).0);
    assert_ne!(synth_pair(20, 24, 1, 3).0, synth_pair(20, 24, 2, 3).0);
    let cfg = SynthConfig {
        pairs: 40,
        height: 8,
        width: 8,
        seed: 1,
        val_fraction: 0.25,
    };
    assert_eq!(split_flags(&cfg).iter().filter(|&&f| f == 2).count(), 10);
}

#[test]
fn textures_have_corners_and_edges() {
    // A crude corner measure: pixels whose 3x3 neighbourhood varies strongly both along x
    // and along y. Flat or purely 1-D patterns would score near zero.
    let (img, _, _) = synth_pair(96, 128, 0, 0);
    let g = |y: usize, x: usize| {
        img.slice(ndarray::s![y, x, ..])
            .iter()
            .map(|&v| v as f32)
            .sum::<f32>()
            / 3.0
    };
    let mut corners = 0;
    for y in 1..95 {
        for x in 1..127 {
            let gx = (g(y, x + 1) - g(y, x - 1)).abs();
            let gy = (g(y + 1, x) - g(y - 1, x)).abs();
            corners += (gx > 20.0 && gy > 20.0) as usize;
        }
    }
    assert!(corners > 200, "{corners} corner-like pixels");
}
