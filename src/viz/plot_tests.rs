use super::super::canvas::{H, LEGEND_BAND, SWATCH, TITLE_BAND, W};
use super::*;

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("ff-plot-{}-{name}.png", std::process::id()))
}

fn dark(p: &image::Rgb<u8>) -> bool {
    p.0.iter().all(|&v| v < 100)
}

const RED: [u8; 3] = [200, 0, 0];
const BLUE: [u8; 3] = [40, 90, 200];

fn curve() -> Vec<(f64, f64)> {
    (0..200)
        .map(|i| {
            (
                i as f64,
                2.0 / (1.0 + i as f64 * 0.05) + 0.3 * ((i * 7919) % 13) as f64 / 13.0,
            )
        })
        .collect()
}

#[test]
fn line_plot_has_size_title_and_legend_swatches() {
    let (a, b) = (
        curve(),
        curve().iter().map(|p| (p.0, p.1 * 0.7)).collect::<Vec<_>>(),
    );
    let series = [
        Series::new(&a, RED, "raft").smoothed(11),
        Series::new(&b, BLUE, "focusraft"),
    ];
    let plot = Plot {
        title: "training loss",
        x_label: "step",
        y_label: "loss",
        log_y: false,
    };
    let path = tmp("titled");
    line_plot(&path, &plot, &series).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (W, H));
    let title_ink = (0..TITLE_BAND).flat_map(|y| (0..W).map(move |x| (x, y)));
    let title_ink = title_ink
        .filter(|&(x, y)| dark(img.get_pixel(x, y)))
        .count();
    assert!(title_ink > 50, "{title_ink} dark pixels in the title band");
    // a full swatch-sized block of each series colour in the legend row
    for c in [RED, BLUE] {
        let n = (TITLE_BAND..TITLE_BAND + LEGEND_BAND)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0 == c)
            .count() as i32;
        assert!(n >= SWATCH.0 * SWATCH.1, "colour {c:?}: {n} legend pixels");
    }
    // the smoothed red line and its faint raw line are both drawn
    let body = |c: [u8; 3]| {
        img.enumerate_pixels()
            .filter(|(_, y, p)| *y > TITLE_BAND + LEGEND_BAND && p.0 == c)
            .count()
    };
    assert!(body(RED) > 300, "smoothed line: {} pixels", body(RED));
    let pale = faint(RED, 0.35);
    assert!(
        body([pale.0, pale.1, pale.2]) > 100,
        "raw line under the smoothed one"
    );
    std::fs::remove_file(&path).unwrap();

    // the same without a title: the band stays white
    let path = tmp("untitled");
    line_plot(&path, &Plot { title: "", ..plot }, &series).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    let ink = (0..TITLE_BAND).flat_map(|y| (0..W).map(move |x| (x, y)));
    assert_eq!(ink.filter(|&(x, y)| dark(img.get_pixel(x, y))).count(), 0);
    std::fs::remove_file(&path).unwrap();
}

/// Keeps the picture for a look when `FF_KEEP_PNG` is set, else removes it.
fn done(path: &std::path::Path) {
    if std::env::var_os("FF_KEEP_PNG").is_none() {
        std::fs::remove_file(path).unwrap();
    }
}

#[test]
fn zoom_panel_shows_the_fine_tunes_apart() {
    const GREY: [u8; 3] = [120, 120, 120];
    const GREEN: [u8; 3] = [40, 160, 90];
    let noise = |i: usize| 0.6 * (((i * 7919) % 13) as f64 / 13.0 - 0.5);
    let pre: Vec<(f64, f64)> = (0..3000)
        .map(|i| (i as f64, 6.0 / (1.0 + i as f64 * 0.002) + 2.2 + noise(i)))
        .collect();
    // three fine-tunes of 100 steps after step 3000, 0.1 px apart on average
    let tunes: Vec<Vec<(f64, f64)>> = (0..3)
        .map(|k| {
            (1..=100)
                .map(|i| {
                    let x = 3000.0 + i as f64;
                    (
                        x,
                        3.0 - 0.1 * k as f64 - 0.003 * i as f64 + noise(i + 31 * k),
                    )
                })
                .collect()
        })
        .collect();
    let colours = [GREY, BLUE, GREEN, RED];
    let labels = [
        "RAFT pre-trained",
        "RAFT L_p",
        "RAFT L_mix",
        "FocusRAFT L_mix",
    ];
    let all: Vec<&Vec<(f64, f64)>> = std::iter::once(&pre).chain(&tunes).collect();
    let series: Vec<Series> = all
        .iter()
        .enumerate()
        .map(|(i, p)| Series::new(p, colours[i], labels[i]).smoothed(21))
        .collect();
    let zoom = Zoom {
        x: 2985.0..3100.0,
        title: "fine-tuning steps (moving means)",
        x_label: "step",
    };
    let plot = Plot {
        title: "training EPE per step",
        x_label: "step",
        y_label: "end-point error (px)",
        log_y: true,
    };
    let path = tmp("zoom");
    line_plot_with_zoom(&path, &plot, &series, &zoom).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (ZOOM_W, H));
    let split = (ZOOM_W as f64 * FULL_SHARE) as u32;
    let count = |c: [u8; 3], xs: std::ops::Range<u32>| {
        img.enumerate_pixels()
            .filter(|(x, y, p)| xs.contains(x) && *y > TITLE_BAND + LEGEND_BAND && p.0 == c)
            .count()
    };
    // each fine-tune's smoothed line runs across the zoomed panel, in its own colour
    for c in [BLUE, GREEN, RED] {
        let n = count(c, split..ZOOM_W);
        assert!(n > 400, "colour {c:?}: {n} pixels in the zoom panel");
    }
    // the full panel shades the zoomed span and still draws the pre-training
    assert!(count([242, 242, 236], 0..split) > 200, "no shaded span");
    assert!(count(GREY, 0..split) > 300);
    // the zoom panel has its caption
    let caption_ink = img
        .enumerate_pixels()
        .filter(|(x, y, p)| {
            *x > split
                && (TITLE_BAND + LEGEND_BAND..TITLE_BAND + LEGEND_BAND + 24).contains(y)
                && dark(p)
        })
        .count();
    assert!(caption_ink > 50, "{caption_ink}");
    done(&path);
}

#[test]
fn log_axis_and_bad_points_are_handled() {
    let pts = [(0.0, 10.0), (1.0, 0.0), (2.0, f64::NAN), (3.0, 0.1)];
    let plot = Plot {
        title: "log",
        log_y: true,
        ..Plot::default()
    };
    let path = tmp("log");
    line_plot(&path, &plot, &[Series::new(&pts, RED, "")]).unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert!(img.pixels().filter(|p| p.0 == RED).count() > 100);
    // an empty plot still draws
    line_plot(&path, &plot, &[]).unwrap();
    std::fs::remove_file(&path).unwrap();
}

#[test]
fn log_ticks_fit_the_range() {
    let close = |a: &[f64], b: &[f64]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9 * y)
    };
    let t = log_ticks(0.95f64.log10(), 9.5f64.log10());
    assert!(
        close(&t, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]),
        "{t:?}"
    );
    let t = log_ticks(-2.5, 0.2);
    assert!(
        close(&t, &[0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0]),
        "{t:?}"
    );
    assert!(close(
        &log_ticks(-0.2, 6.3),
        &[1.0, 10.0, 100.0, 1e3, 1e4, 1e5, 1e6]
    ));
    assert_eq!(log_ticks(0.31, 0.39).len(), 5);
}

#[test]
fn scatter_draws_dots_in_their_colours() {
    let a: Vec<(f64, f64)> = (0..50)
        .map(|i| ((i as f64).sin(), (i as f64 * 0.7).cos()))
        .collect();
    let b: Vec<(f64, f64)> = a.iter().map(|p| (p.0 + 3.0, p.1)).collect();
    let plot = Plot {
        title: "PCA",
        x_label: "PC 1",
        y_label: "PC 2",
        log_y: false,
    };
    let path = tmp("scatter");
    scatter_plot(
        &path,
        &plot,
        &[
            Series::new(&a, RED, "key points"),
            Series::new(&b, BLUE, "random"),
        ],
    )
    .unwrap();
    let img = image::open(&path).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (W, H));
    for c in [RED, BLUE] {
        assert!(img.pixels().filter(|p| p.0 == c).count() > 50 * 10, "{c:?}");
    }
    std::fs::remove_file(&path).unwrap();
}
