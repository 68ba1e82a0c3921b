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
fn displacements_follow_flyingchairs_scaled_to_the_frame() {
    // median translations of 1.5 % (background) and 3 % (objects) of the width, with
    // rotations and scalings on top: a mean displacement of 3-5 px at 128 wide
    let (h, w) = (96, 128);
    let (mut sum, mut n, mut top) = (0.0f64, 0usize, 0f32);
    for i in 0..20 {
        let (_, _, flow) = synth_pair(h, w, 4, i);
        let mut pair_max = 0f32;
        for v in flow.lanes(ndarray::Axis(2)) {
            let m = v[0].hypot(v[1]);
            sum += m as f64;
            n += 1;
            pair_max = pair_max.max(m);
        }
        assert!(pair_max > 1.0, "pair {i} barely moves: {pair_max}");
        top = top.max(pair_max);
    }
    let mean = sum / n as f64;
    assert!((2.5..5.0).contains(&mean), "mean displacement {mean}");
    assert!(
        top > 8.0 && top < 0.35 * w as f32,
        "largest displacement {top}"
    );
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
