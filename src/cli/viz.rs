//! `focusflow viz`: colours a flow file with the Middlebury wheel (as flow_vis / RAFT's
//! `flow_viz.flow_to_image`) and writes a PNG.

use crate::data::io::{read_flo, read_kitti_flow, read_pfm_flow, write_png_rgb};
use crate::viz::flow_color::flow_to_color;
use anyhow::{bail, Context};
use clap::Args;
use std::path::PathBuf;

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
}

/// Runs `focusflow viz`.
pub fn run(args: &VizArgs) -> anyhow::Result<()> {
    if let Some(m) = args.max_flow {
        if !(m.is_finite() && m > 0.0) {
            bail!("--max-flow must be a positive number of pixels, got {m}");
        }
    }
    let ext = args
        .flow
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let (flow, valid) = match ext.as_deref() {
        Some("flo") => (read_flo(&args.flow)?, None),
        Some("pfm") => (read_pfm_flow(&args.flow)?, None),
        Some("png") => {
            let (flow, valid) = read_kitti_flow(&args.flow)?;
            (flow, Some(valid))
        }
        _ => bail!(
            "{}: unknown flow file extension (expected .flo, .pfm or .png)",
            args.flow.display()
        ),
    };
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
    use ndarray::{array, Array2};

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("focusflow-cli-viz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn colours_flo_and_kitti_files_and_blacks_out_invalid_pixels() {
        let flow = array![[[0.0f32, 0.0], [2.0, 0.0]], [[0.0, -2.0], [-1.0, 1.0]]];
        let flo = temp("f.flo");
        write_flo(&flo, &flow.view()).unwrap();
        let out = temp("f.png");
        run(&VizArgs {
            flow: flo,
            out: out.clone(),
            max_flow: None,
        })
        .unwrap();
        assert_eq!(
            read_rgb(&out).unwrap(),
            flow_to_color(&flow.view(), None, None)
        );

        let mut valid = Array2::from_elem((2, 2), true);
        valid[[1, 1]] = false;
        let kitti = temp("k.png");
        write_kitti_flow(&kitti, &flow.view(), &valid.view()).unwrap();
        let out = temp("k_viz.png");
        run(&VizArgs {
            flow: kitti,
            out: out.clone(),
            max_flow: Some(4.0),
        })
        .unwrap();
        let image = read_rgb(&out).unwrap();
        assert_eq!(image.slice(ndarray::s![1, 1, ..]), array![0u8, 0, 0]);
        assert_eq!(image.slice(ndarray::s![0, 0, ..]), array![255u8, 255, 255]);
    }

    #[test]
    fn rejects_bad_max_flow_and_unknown_extensions() {
        let args = |flow: &str, max_flow| VizArgs {
            flow: flow.into(),
            out: temp("x.png"),
            max_flow,
        };
        let err = run(&args("a.flo", Some(0.0))).unwrap_err().to_string();
        assert!(err.contains("--max-flow"), "{err}");
        let err = run(&args("a.txt", None)).unwrap_err().to_string();
        assert!(err.contains("a.txt") && err.contains("extension"), "{err}");
    }
}
