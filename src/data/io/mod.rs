//! Real file formats, parsed strictly: Middlebury `.flo`, PFM (FlyingThings3D), KITTI 16-bit
//! PNG flow, and 8-bit images (PPM P6 / PGM P5 by hand; PNG and JPEG through the `image` crate).
//!
//! Every format has a byte-level `decode_*` / `encode_*` pair (pure, no file system; the fuzz
//! tests drive these) and a `read_*` / `write_*` pair that adds the path to every error.
//! Parsers reject a wrong tag, a truncated file, trailing bytes, and header dimensions that do
//! not match the file size, and they check dimensions against the file size *before*
//! allocating anything from them. Layouts are `[H, W, C]` row-major, top row first.

pub mod flo;
pub mod image;
pub mod kitti_png;
pub mod pfm;
pub mod pnm;

use ndarray::{Array2, Array3, Axis};
use std::path::{Path, PathBuf};

pub use self::flo::{dense_valid, read_flo, write_flo, UNKNOWN_FLOW_THRESH};
pub use self::image::{read_rgb, write_png_gray, write_png_rgb};
pub use self::kitti_png::{read_kitti_flow, write_kitti_flow};
pub use self::pfm::{read_pfm, read_pfm_flow, write_pfm};
pub use self::pnm::write_ppm;

/// Why reading or writing a file failed. Both variants name the file.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The operating system refused (missing file, permissions, disk full).
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error (shown in the message, so not repeated as a `source`).
        error: std::io::Error,
    },
    /// The bytes are not a valid file of the expected format, or the data to write is not
    /// representable in it.
    #[error("{}: {problem}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What was wrong, e.g. "truncated: header says 640x480 (2457612 bytes), file has 1000".
        problem: String,
    },
}

/// The format-level error, before a path is attached: a human-readable description.
pub type FormatError = String;

/// Result of the file-level functions in this module.
pub type Result<T> = std::result::Result<T, IoError>;

/// Attaches `path` to a format problem.
pub(crate) fn format_err(path: &Path, problem: FormatError) -> IoError {
    IoError::Format {
        path: path.to_path_buf(),
        problem,
    }
}

/// Reads a whole file; the OS error names the path.
pub(crate) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|error| IoError::Io {
        path: path.to_path_buf(),
        error,
    })
}

/// Writes a whole file; the OS error names the path.
pub(crate) fn write_bytes(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|error| IoError::Io {
        path: path.to_path_buf(),
        error,
    })
}

/// Checks `0 < width, height` and that `width * height * bytes_per_pixel` (in u64, no overflow)
/// equals `available` bytes. Returns the pixel count on success.
pub(crate) fn check_payload(
    width: u64,
    height: u64,
    bytes_per_pixel: u64,
    available: usize,
) -> std::result::Result<usize, FormatError> {
    if width == 0 || height == 0 {
        return Err(format!("empty image: {width}x{height} (W x H)"));
    }
    let needed = width
        .checked_mul(height)
        .and_then(|n| n.checked_mul(bytes_per_pixel))
        .ok_or_else(|| format!("dimensions {width}x{height} overflow"))?;
    let available = available as u64;
    if needed > available {
        return Err(format!(
            "truncated: header says {width}x{height} ({needed} data bytes), file has {available}"
        ));
    }
    if needed < available {
        return Err(format!(
            "{} trailing bytes after {width}x{height} data ({needed} data bytes)",
            available - needed
        ));
    }
    Ok((width * height) as usize)
}

/// `[H, W, channels]` u8 samples -> `[H, W, 3]` RGB (gray promoted, alpha dropped).
pub(crate) fn to_rgb(
    h: usize,
    w: usize,
    channels: usize,
    samples: Vec<u8>,
) -> std::result::Result<Array3<u8>, FormatError> {
    let image = Array3::from_shape_vec((h, w, channels), samples).map_err(|e| e.to_string())?;
    let rgb = match channels {
        3 => image,
        4 => image.slice(ndarray::s![.., .., 0..3]).to_owned(),
        1 | 2 => {
            let gray = image.index_axis(Axis(2), 0);
            ndarray::stack(Axis(2), &[gray, gray, gray]).map_err(|e| e.to_string())?
        }
        c => return Err(format!("unsupported channel count {c}")),
    };
    Ok(rgb)
}

/// A flow field read from any supported flow file, with its validity mask.
#[derive(Clone, Debug, PartialEq)]
pub struct FlowFile {
    /// `[H, W, 2]`, (u, v) = (+x, +y), mapping frame 1 to frame 2.
    pub flow: Array3<f32>,
    /// `[H, W]`: KITTI's B channel, or RAFT's dense rule `|u| < 1000 && |v| < 1000`
    /// for `.flo` and `.pfm` (see [`dense_valid`]).
    pub valid: Array2<bool>,
}

/// Reads a flow file chosen by extension: `.flo` (Middlebury), `.pfm` (FlyingThings3D, first two
/// channels) or `.png` (KITTI 16-bit).
pub fn read_flow(path: &Path) -> Result<FlowFile> {
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("flo") => {
            let flow = read_flo(path)?;
            let valid = dense_valid(&flow.view());
            Ok(FlowFile { flow, valid })
        }
        Some("pfm") => {
            let flow = read_pfm_flow(path)?;
            let valid = dense_valid(&flow.view());
            Ok(FlowFile { flow, valid })
        }
        Some("png") => {
            let (flow, valid) = read_kitti_flow(path)?;
            Ok(FlowFile { flow, valid })
        }
        _ => Err(format_err(
            path,
            "unknown flow file extension (expected .flo, .pfm or .png)".to_string(),
        )),
    }
}

#[cfg(test)]
pub(crate) mod test_util {
    use std::ops::Deref;
    use std::path::{Path, PathBuf};

    /// A path named `name` in a fresh temp folder, removed with the folder when dropped.
    pub struct TempPath {
        _dir: tempfile::TempDir,
        path: PathBuf,
    }

    impl Deref for TempPath {
        type Target = Path;
        fn deref(&self) -> &Path {
            &self.path
        }
    }

    impl AsRef<Path> for TempPath {
        fn as_ref(&self) -> &Path {
            &self.path
        }
    }

    /// A fresh path named `name` (so its extension is `name`'s) that nothing else uses.
    pub fn temp_path(name: &str) -> TempPath {
        let dir = tempfile::tempdir().expect("temp dir");
        let path = dir.path().join(name);
        TempPath { _dir: dir, path }
    }

    /// CRC-32 (ISO 3309, as PNG chunks use), bit by bit.
    pub fn crc32(bytes: &[u8]) -> u32 {
        let mut crc = !0u32;
        for &b in bytes {
            crc ^= u32::from(b);
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xEDB8_8320
                } else {
                    crc >> 1
                };
            }
        }
        !crc
    }
}

#[cfg(test)]
mod fuzz;

#[cfg(test)]
mod tests {
    use super::test_util::temp_path;
    use super::*;
    use ndarray::array;

    #[test]
    fn read_flow_dispatches_on_extension_and_derives_dense_validity() {
        let flow = array![[[1.0f32, -2.0], [1e10, 0.5]]];
        let path = temp_path("dispatch.flo");
        write_flo(&path, &flow.view()).unwrap();
        let file = read_flow(&path).unwrap();
        assert_eq!(file.flow, flow);
        assert_eq!(file.valid, array![[true, false]]);

        let path = temp_path("dispatch.pfm");
        let pfm = array![[[1.0f32, 2.0, 0.0], [3.0, 4.0, 0.0]]];
        write_pfm(&path, &pfm.view()).unwrap();
        assert_eq!(
            read_flow(&path).unwrap().flow,
            array![[[1.0f32, 2.0], [3.0, 4.0]]]
        );

        let err = read_flow(&temp_path("flow.txt")).unwrap_err().to_string();
        assert!(
            err.contains("flow.txt") && err.contains("extension"),
            "{err}"
        );
    }

    #[test]
    fn missing_file_error_names_the_path() {
        let err = read_flo(Path::new("/nonexistent/dir/x.flo")).unwrap_err();
        assert!(matches!(err, IoError::Io { .. }));
        assert!(
            err.to_string().starts_with("/nonexistent/dir/x.flo: "),
            "{err}"
        );
    }

    #[test]
    fn check_payload_reports_truncation_trailing_bytes_and_overflow() {
        assert_eq!(check_payload(3, 2, 4, 24), Ok(6));
        assert!(check_payload(3, 2, 4, 23)
            .unwrap_err()
            .contains("truncated"));
        assert!(check_payload(3, 2, 4, 25)
            .unwrap_err()
            .contains("1 trailing"));
        assert!(check_payload(0, 2, 4, 0).unwrap_err().contains("empty"));
        assert!(check_payload(u64::MAX, 3, 4, 0)
            .unwrap_err()
            .contains("overflow"));
    }
}
