//! `focusflow viz`: colours a flow file with the Middlebury wheel (as flow_vis / RAFT's
//! `flow_viz.flow_to_image`) and writes a PNG; with `--frames` and `--mask`, draws the paper's
//! key-point matching picture instead (predicted matches green, ground truth blue).

use crate::data::io::{read_flo, read_kitti_flow, read_pfm_flow, read_rgb, write_png_rgb};
use crate::viz::flow_color::flow_to_color;
use crate::viz::matches::{draw_matches, matches_from_flow};
use anyhow::{bail, Context};
use clap::Args;
use ndarray::{Array2, Array3};
use std::path::{Path, PathBuf};

/// Arguments of `focusflow viz`.
#[derive(Args, Debug)]
pub struct VizArgs {
    /// Flow file: Middlebury `.flo`, FlyingThings3D `.pfm`, or KITTI 16-bit `.png`
    /// (its invalid pixels are drawn black).
    pub flow: PathBuf,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Normalize by this radius in pixels instead of the largest flow radius (+1e-5), so
    /// several pictures share one scale; larger flows are darkened.
    #[arg(long)]
    pub max_flow: Option<f32>,
    /// Draw key-point matches instead: frame 1 and frame 2 (PPM, PNG or JPEG), with FLOW as
    /// the predicted flow.
    #[arg(long, num_args = 2, value_names = ["IMG1", "IMG2"], requires = "mask")]
    pub frames: Option<Vec<PathBuf>>,
    /// Key-point mask of frame 1 (non-zero channel 0 = a key point), as the mask folders store.
    #[arg(long, requires = "frames")]
    pub mask: Option<PathBuf>,
    /// Ground-truth flow for the matches picture (blue points).
    #[arg(long, requires = "frames")]
    pub gt: Option<PathBuf>,
    /// At most this many matches are drawn (every k-th key point in raster order).
    #[arg(long, default_value_t = 300)]
    pub max_points: usize,
}

/// Reads a flow file by extension; the validity mask only for KITTI PNGs (dense formats keep
/// flow_vis's behaviour: only unknown flow > 1e9 is blacked out).
fn read_any_flow(path: &Path) -> anyhow::Result<(Array3<f32>, Option<Array2<bool>>)> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    Ok(match ext.as_deref() {
        Some("flo") => (read_flo(path)?, None),
        Some("pfm") => (read_pfm_flow(path)?, None),
        Some("png") => {
            let (flow, valid) = read_kitti_flow(path)?;
            (flow, Some(valid))
        }
        _ => bail!(
            "{}: unknown flow file extension (expected .flo, .pfm or .png)",
            path.display()
        ),
    })
}

/// Key points of a mask image: every pixel whose channel 0 is non-zero, thinned to at most
/// `max_points` by keeping every k-th in raster order.
fn mask_points(path: &Path, max_points: usize) -> anyhow::Result<Vec<[f32; 2]>> {
    let mask = read_rgb(path)?;
    let all: Vec<[f32; 2]> = mask
        .indexed_iter()
        .filter(|&((_, _, c), &v)| c == 0 && v > 0)
        .map(|((y, x, _), _)| [x as f32, y as f32])
        .collect();
    let step = all.len().div_ceil(max_points.max(1)).max(1);
    Ok(all.into_iter().step_by(step).collect())
}

/// The matches picture of `--frames`, `--mask` and optional `--gt`.
fn matches_picture(
    args: &VizArgs,
    frames: &[PathBuf],
    flow: &Array3<f32>,
) -> anyhow::Result<Array3<u8>> {
    let (img1, img2) = (read_rgb(&frames[0])?, read_rgb(&frames[1])?);
    let mask = args.mask.as_ref().context("--frames needs --mask")?;
    if (img1.dim().0, img1.dim().1) != (flow.dim().0, flow.dim().1) {
        bail!(
            "{} is {}x{} but the flow {} is {}x{}",
            frames[0].display(),
            img1.dim().1,
            img1.dim().0,
            args.flow.display(),
            flow.dim().1,
            flow.dim().0
        );
    }
    let points = mask_points(mask, args.max_points)?;
    let gt = args.gt.as_deref().map(read_any_flow).transpose()?;
    let gt_flow = gt.as_ref().map(|(f, _)| f.view());
    let gt_valid = gt.as_ref().and_then(|(_, v)| v.as_ref()).map(|v| v.view());
    let matches = matches_from_flow(&points, &flow.view(), gt_flow.as_ref(), gt_valid.as_ref());
    println!("{} key-point matches", matches.len());
    Ok(draw_matches(&img1.view(), &img2.view(), &matches))
}

/// Runs `focusflow viz`.
pub fn run(args: &VizArgs) -> anyhow::Result<()> {
    if let Some(m) = args.max_flow {
        if !(m.is_finite() && m > 0.0) {
            bail!("--max-flow must be a positive number of pixels, got {m}");
        }
    }
    let (flow, valid) = read_any_flow(&args.flow)?;
    if let Some(frames) = &args.frames {
        let picture = matches_picture(args, frames, &flow)?;
        write_png_rgb(&args.out, &picture.view())?;
        println!("matches -> {}", args.out.display());
        return Ok(());
    }
    let image = flow_to_color(
        &flow.view(),
        valid.as_ref().map(|v| v.view()).as_ref(),
        args.max_flow,
    );
    write_png_rgb(&args.out, &image.view())
        .with_context(|| format!("writing the flow picture of {}", args.flow.display()))?;
    let (h, w, _) = image.dim();
    println!(
        "{} -> {} ({w}x{h})",
        args.flow.display(),
        args.out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::io::{read_rgb, write_flo, write_kitti_flow};
    use crate::viz::matches::{BLUE, GREEN};
    use ndarray::array;

    /// A fresh temp folder (removed when dropped) and a path maker in it.
    fn temp_dir() -> (tempfile::TempDir, impl Fn(&str) -> PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let root = dir.path().to_path_buf();
        (dir, move |name: &str| root.join(name))
    }

    fn args(flow: PathBuf, out: PathBuf, max_flow: Option<f32>) -> VizArgs {
        VizArgs {
            flow,
            out,
            max_flow,
            frames: None,
            mask: None,
            gt: None,
            max_points: 300,
        }
    }

    #[test]
    fn draws_matches_from_a_mask_with_ground_truth() {
        let (_dir, temp) = temp_dir();
        let flow =
            Array3::from_shape_fn((20, 30, 2), |(_, _, c)| if c == 0 { 5.0f32 } else { 2.0 });
        let pred = temp("pred.flo");
        write_flo(&pred, &flow.view()).unwrap();
        let gt = temp("gt.flo");
        write_flo(&gt, &flow.mapv(|f| f + 4.0).view()).unwrap();
        let frame = Array3::from_elem((20, 30, 3), 40u8);
        let (img1, img2) = (temp("m1.ppm"), temp("m2.ppm"));
        crate::data::io::write_ppm(&img1, &frame.view()).unwrap();
        crate::data::io::write_ppm(&img2, &frame.view()).unwrap();
        let mut mask = Array2::<u8>::zeros((20, 30));
        mask[[10, 8]] = 255;
        let mask_path = temp("mask.png");
        crate::data::io::write_png_gray(&mask_path, &mask.view()).unwrap();
        let out = temp("matches.png");
        let mut a = args(pred, out.clone(), None);
        a.frames = Some(vec![img1, img2]);
        a.mask = Some(mask_path);
        a.gt = Some(gt);
        run(&a).unwrap();
        let pic = read_rgb(&out).unwrap();
        let px = |x: usize, y: usize| [pic[[y, x, 0]], pic[[y, x, 1]], pic[[y, x, 2]]];
        let dx = pic.dim().1 - 30;
        assert_eq!(px(8, 10), GREEN);
        assert_eq!(px(dx + 13, 12), GREEN);
        assert_eq!(px(dx + 17, 16), BLUE);
    }

    #[test]
    fn colours_flo_and_kitti_files_and_blacks_out_invalid_pixels() {
        let (_dir, temp) = temp_dir();
        let flow = array![[[0.0f32, 0.0], [2.0, 0.0]], [[0.0, -2.0], [-1.0, 1.0]]];
        let flo = temp("f.flo");
        write_flo(&flo, &flow.view()).unwrap();
        let out = temp("f.png");
        run(&args(flo, out.clone(), None)).unwrap();
        assert_eq!(
            read_rgb(&out).unwrap(),
            flow_to_color(&flow.view(), None, None)
        );

        let mut valid = Array2::from_elem((2, 2), true);
        valid[[1, 1]] = false;
        let kitti = temp("k.png");
        write_kitti_flow(&kitti, &flow.view(), &valid.view()).unwrap();
        let out = temp("k_viz.png");
        run(&args(kitti, out.clone(), Some(4.0))).unwrap();
        let image = read_rgb(&out).unwrap();
        assert_eq!(image.slice(ndarray::s![1, 1, ..]), array![0u8, 0, 0]);
        assert_eq!(image.slice(ndarray::s![0, 0, ..]), array![255u8, 255, 255]);
    }

    #[test]
    fn rejects_bad_max_flow_and_unknown_extensions() {
        let (_dir, temp) = temp_dir();
        let err = run(&args("a.flo".into(), temp("x.png"), Some(0.0)))
            .unwrap_err()
            .to_string();
        assert!(err.contains("--max-flow"), "{err}");
        let err = run(&args("a.txt".into(), temp("x.png"), None))
            .unwrap_err()
            .to_string();
        assert!(err.contains("a.txt") && err.contains("extension"), "{err}");
    }
}
