//! `focusflow infer --frames DIR|GLOB --out DIR [--pairs consecutive|first] [--detector D]`:
//! flow over a sequence of frames, sorted by file name.
//!
//! For every pair, `OUT/<stem1>_to_<stem2>.flo` and `OUT/<stem1>_to_<stem2>.png` (Middlebury
//! colours). All pictures share one colour-wheel scale, the largest flow magnitude over the
//! whole sequence (+1e-5, as flow_vis), so that colours compare across pairs: flows are
//! written first, then read back and coloured. With `--detector`, `OUT/<stem>_<type>.png` is
//! every frame's key-point mask, as `focusflow keypoints` writes it (and FocusFlow models get
//! it as frame 1's mask).

use std::path::{Path, PathBuf};

use anyhow::{ensure, Context, Result};
use clap::ValueEnum;
use indicatif::{ProgressBar, ProgressStyle};
use ndarray::{Array3, Axis};

use crate::data::io::flo::{read_flo, write_flo};
use crate::data::io::image::{read_rgb, write_png_rgb};
use crate::data::io::write_png_gray;
use crate::eval::flow_masks::frame_mask;
use crate::viz::flow_color::flow_to_color;

/// Which pairs of a sequence get a flow.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PairsArg {
    /// Frame i -> frame i + 1.
    Consecutive,
    /// The first frame -> every other frame.
    First,
}

/// Image extensions read from a frames folder.
const EXTENSIONS: [&str; 6] = ["png", "ppm", "pgm", "pnm", "jpg", "jpeg"];

/// `*` (any run of characters) and `?` (one character) against a file name.
fn wildcard(pattern: &[char], name: &[char]) -> bool {
    match (pattern.first(), name.first()) {
        (None, None) => true,
        (Some('*'), _) => {
            wildcard(&pattern[1..], name) || (!name.is_empty() && wildcard(pattern, &name[1..]))
        }
        (Some('?'), Some(_)) => wildcard(&pattern[1..], &name[1..]),
        (Some(p), Some(n)) if p == n => wildcard(&pattern[1..], &name[1..]),
        _ => false,
    }
}

/// The frames of `spec`: a folder's images, or the files matching a pattern whose wildcards
/// are in the file name; sorted by name.
pub fn list_frames(spec: &str) -> Result<Vec<PathBuf>> {
    let path = Path::new(spec);
    let (dir, pattern): (PathBuf, Option<Vec<char>>) = if path.is_dir() {
        (path.to_path_buf(), None)
    } else {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        ensure!(
            name.contains(['*', '?']),
            "--frames {spec}: neither a folder nor a pattern with * or ? in its file name"
        );
        let dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        (dir, Some(name.chars().collect()))
    };
    let rd = std::fs::read_dir(&dir).with_context(|| format!("listing {}", dir.display()))?;
    let mut frames = Vec::new();
    for e in rd {
        let p = e
            .with_context(|| format!("listing {}", dir.display()))?
            .path();
        let name: Vec<char> = p
            .file_name()
            .map(|n| n.to_string_lossy().chars().collect())
            .unwrap_or_default();
        let ext_ok = p
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
        let keep = match &pattern {
            Some(pat) => wildcard(pat, &name),
            None => ext_ok,
        };
        if keep && p.is_file() {
            frames.push(p);
        }
    }
    frames.sort();
    ensure!(
        frames.len() >= 2,
        "--frames {spec}: {} frame(s) found, at least 2 needed",
        frames.len()
    );
    Ok(frames)
}

/// The `(frame 1, frame 2)` indices of the pairs of `n` frames.
pub fn pair_indices(n: usize, pairs: PairsArg) -> Vec<(usize, usize)> {
    match pairs {
        PairsArg::Consecutive => (1..n).map(|i| (i - 1, i)).collect(),
        PairsArg::First => (1..n).map(|i| (0, i)).collect(),
    }
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Reads frame `path`, which must be `want` (`(H, W)`) when given.
fn read_frame(path: &Path, want: Option<(usize, usize)>) -> Result<Array3<u8>> {
    let img = read_rgb(path)?;
    let (h, w, _) = img.dim();
    if let Some((wh, ww)) = want {
        ensure!(
            (h, w) == (wh, ww),
            "{}: frame is {w}x{h} but the sequence's first frame is {ww}x{wh}",
            path.display()
        );
    }
    Ok(img)
}

/// What `focusflow infer --frames` computes and where it writes it.
pub struct FramesRun<'a> {
    /// Which pairs get a flow.
    pub pairs: PairsArg,
    /// The detector whose mask of every frame is written beside the flows.
    pub detector: Option<crate::data::keypoints::detect::Detector>,
    /// Whether the network takes frame 1's mask (a FocusFlow model).
    pub needs_mask: bool,
    /// The output folder.
    pub out: &'a Path,
}

/// Runs `focusflow infer --frames` over `frames` (from [`list_frames`]): `flow(im1, im2,
/// mask1)` is the loaded network, given frame 1's mask when `run.needs_mask`.
pub fn run_frames(
    frames: &[PathBuf],
    run: &FramesRun,
    flow: impl Fn(&Array3<u8>, &Array3<u8>, Option<&Array3<u8>>) -> Result<Array3<f32>>,
) -> Result<()> {
    let out = run.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let pairs = pair_indices(frames.len(), run.pairs);
    let bar = ProgressBar::new(pairs.len() as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:40} {pos}/{len} pairs {elapsed_precise} eta {eta} {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let size = {
        let first = read_frame(&frames[0], None)?;
        (first.dim().0, first.dim().1)
    };
    // Masks: every frame once, as `focusflow keypoints` writes them.
    let mut masks: Vec<Option<Array3<u8>>> = vec![None; frames.len()];
    if let Some(det) = run.detector {
        for (i, f) in frames.iter().enumerate() {
            let m = frame_mask(f, det)?;
            ensure!(
                m.dim() == size,
                "{}: frame is {}x{} but the sequence's first frame is {}x{}",
                f.display(),
                m.dim().1,
                m.dim().0,
                size.1,
                size.0
            );
            let p = out.join(format!("{}_{}.png", stem(f), det.mask_type()));
            write_png_gray(&p, &m.view())?;
            masks[i] = Some(m.insert_axis(Axis(2)));
        }
    }
    let mut written = Vec::with_capacity(pairs.len());
    let mut max_rad = 0.0f32;
    let mut cache: Option<(usize, Array3<u8>)> = None;
    for &(a, b) in &pairs {
        let im1 = match cache.take() {
            Some((i, img)) if i == a => img,
            _ => read_frame(&frames[a], Some(size))?,
        };
        let im2 = read_frame(&frames[b], Some(size))?;
        // masks are written for every model, but only FocusFlow models take one
        let mask1 = masks[a].as_ref().filter(|_| run.needs_mask);
        let flow = flow(&im1, &im2, mask1)
            .with_context(|| format!("flow {} -> {}", frames[a].display(), frames[b].display()))?;
        for uv in flow.lanes(Axis(2)) {
            let r = (uv[0] * uv[0] + uv[1] * uv[1]).sqrt();
            if r.is_finite() {
                max_rad = max_rad.max(r);
            }
        }
        let name = out.join(format!("{}_to_{}", stem(&frames[a]), stem(&frames[b])));
        let flo = name.with_extension("flo");
        write_flo(&flo, &flow.view())?;
        written.push(name);
        // keep the frame the next pair starts from
        cache = match run.pairs {
            PairsArg::Consecutive => Some((b, im2)),
            PairsArg::First => Some((a, im1)),
        };
        bar.set_message(format!("max |flow| {max_rad:.2} px"));
        bar.inc(1);
    }
    bar.finish_and_clear();
    let norm = max_rad + 1e-5;
    for name in &written {
        let flow = read_flo(&name.with_extension("flo"))?;
        let png = name.with_extension("png");
        write_png_rgb(&png, &flow_to_color(&flow.view(), None, Some(norm)).view())?;
    }
    eprintln!(
        "{} flows and pictures written to {} (one colour scale: max |flow| {max_rad:.3} px)",
        written.len(),
        out.display()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wildcards_match_file_names() {
        let m = |p: &str, n: &str| {
            wildcard(
                &p.chars().collect::<Vec<_>>(),
                &n.chars().collect::<Vec<_>>(),
            )
        };
        assert!(m("frame_*.png", "frame_0001.png"));
        assert!(m("*_img1.ppm", "00001_img1.ppm"));
        assert!(!m("*_img1.ppm", "00001_img2.ppm"));
        assert!(m("f?.png", "f1.png") && !m("f?.png", "f12.png"));
        assert!(m("*", "") && !m("?", ""));
    }

    #[test]
    fn pairs_of_a_sequence() {
        assert_eq!(
            pair_indices(4, PairsArg::Consecutive),
            vec![(0, 1), (1, 2), (2, 3)]
        );
        assert_eq!(pair_indices(3, PairsArg::First), vec![(0, 1), (0, 2)]);
        assert!(pair_indices(1, PairsArg::First).is_empty());
    }
}
