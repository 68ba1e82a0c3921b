//! Checks a validation set before any pair is evaluated, so a wrong folder fails in a second
//! with the file to fix rather than an hour into a run: both frames of a pair have one size,
//! every mask has its frame's size, and each mask folder holds as many masks as its frame
//! folder holds frames (a folder made for other images fails here even when the names match).
//! Only file headers are read.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use crate::data::datasets::FlowDataset;
use crate::data::keypoints::tree::files_with_ext;

/// `(width, height)` from the file's header.
fn dims(path: &Path) -> Result<(u32, u32)> {
    image::image_dimensions(path).with_context(|| format!("reading the size of {}", path.display()))
}

/// Fails naming the second frame of the first pair whose frames differ in size.
pub fn check_pairs(set: &FlowDataset) -> Result<()> {
    for e in &set.entries {
        let (a, b) = (dims(&e.img1)?, dims(&e.img2)?);
        if a != b {
            bail!(
                "{}: frame 2 is {}x{} but frame 1 {} is {}x{}; fix: both frames of a pair must \
                 have the same size (re-export the pair at one resolution)",
                e.img2.display(),
                b.0,
                b.1,
                e.img1.display(),
                a.0,
                a.1
            );
        }
    }
    Ok(())
}

/// Fails naming the first mask whose size differs from its frame's, or the first mask folder
/// whose number of masks differs from its frame folder's number of frames. `fix` says how to
/// rewrite the masks.
pub fn check_masks(set: &FlowDataset, fix: &str) -> Result<()> {
    let mut folders: BTreeMap<PathBuf, (PathBuf, String)> = BTreeMap::new();
    for e in &set.entries {
        for (img, mask) in [(&e.img1, &e.mask1), (&e.img2, &e.mask2)] {
            let Some(mask) = mask else { continue };
            let (fi, mi) = (dims(img)?, dims(mask)?);
            if fi != mi {
                bail!(
                    "{}: mask is {}x{} but its frame {} is {}x{}: the masks were made from \
                     other images; fix: {fix}",
                    mask.display(),
                    mi.0,
                    mi.1,
                    img.display(),
                    fi.0,
                    fi.1
                );
            }
            if let (Some(fd), Some(md)) = (img.parent(), mask.parent()) {
                let ext = img.extension().map(|x| x.to_string_lossy().into_owned());
                folders
                    .entry(fd.to_path_buf())
                    .or_insert_with(|| (md.to_path_buf(), ext.unwrap_or_default()));
            }
        }
    }
    for (frames, (masks, ext)) in folders {
        let n_frames = files_with_ext(&frames, &ext).len();
        let n_masks = files_with_ext(&masks, "png").len();
        if n_frames != n_masks {
            bail!(
                "{}: {n_masks} masks for the {n_frames} frames of {}: masks are missing or \
                 belong to other images; fix: {fix}",
                masks.display(),
                frames.display()
            );
        }
    }
    Ok(())
}
