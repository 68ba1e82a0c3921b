//! The paper's random 80/20 re-splits of the Sintel and KITTI training sets
//! (`Sintel_split.txt`, `KITTI_split.txt` from the official repository, copied to
//! `data/splits/` and embedded in the crate).
//!
//! Format: a line `training:` followed by one name per line, then a line `val:` followed by
//! names; blank lines are ignored. Sintel lists scene folders (`alley_1`), KITTI lists image
//! file names (`000000_10.png`, `000000_11.png`).
//!
//! FlyingChairs uses its own `FlyingChairs_train_val.txt`: one integer per pair, 1 = train,
//! 2 = val ([`parse_chairs_split`]).

use super::Split;
use std::collections::BTreeSet;

/// The official Sintel split (scene names).
pub const SINTEL_SPLIT: &str = include_str!("../../../data/splits/Sintel_split.txt");
/// The official KITTI 2015 split (image file names).
pub const KITTI_SPLIT: &str = include_str!("../../../data/splits/KITTI_split.txt");

/// Names listed under `training:` and under `val:`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SplitList {
    pub train: BTreeSet<String>,
    pub val: BTreeSet<String>,
}

impl SplitList {
    /// Parses the `training:` / `val:` format. Rejects names before a section header, unknown
    /// headers, and a name listed in both sections.
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut out = SplitList::default();
        let mut section: Option<Split> = None;
        for (no, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() {
                continue;
            }
            if let Some(head) = line.strip_suffix(':') {
                section = Some(match head {
                    "training" | "train" => Split::Train,
                    "val" | "validation" => Split::Val,
                    _ => return Err(format!("line {}: unknown section {line:?}", no + 1)),
                });
                continue;
            }
            let set = match section {
                Some(Split::Train) => &mut out.train,
                Some(Split::Val) => &mut out.val,
                None => {
                    return Err(format!(
                        "line {}: {line:?} before any section header",
                        no + 1
                    ))
                }
            };
            set.insert(line.to_string());
        }
        if let Some(both) = out.train.intersection(&out.val).next() {
            return Err(format!("{both:?} is listed in both training and val"));
        }
        Ok(out)
    }

    /// The names of one split.
    pub fn names(&self, split: Split) -> &BTreeSet<String> {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
        }
    }
}

/// Parses `FlyingChairs_train_val.txt`: whitespace-separated integers, each 1 or 2.
pub fn parse_chairs_split(text: &str) -> Result<Vec<Split>, String> {
    text.split_whitespace()
        .enumerate()
        .map(|(i, tok)| match tok {
            "1" => Ok(Split::Train),
            "2" => Ok(Split::Val),
            _ => Err(format!(
                "entry {}: expected 1 (train) or 2 (val), found {tok:?}",
                i + 1
            )),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn official_splits_have_the_papers_sizes() {
        let s = SplitList::parse(SINTEL_SPLIT).unwrap();
        assert_eq!((s.train.len(), s.val.len()), (18, 5));
        assert!(s.val.contains("ambush_5") && s.train.contains("alley_1"));
        let k = SplitList::parse(KITTI_SPLIT).unwrap();
        // 200 pairs, two frames each, 80/20.
        assert_eq!((k.train.len(), k.val.len()), (320, 80));
        assert!(k.val.contains("000199_11.png"));
    }

    #[test]
    fn malformed_splits_are_rejected() {
        assert!(SplitList::parse("alley_1\n").is_err());
        assert!(SplitList::parse("test:\nx\n").is_err());
        assert!(SplitList::parse("training:\na\nval:\na\n").is_err());
        assert_eq!(
            parse_chairs_split("1\n2\n1\n").unwrap(),
            vec![Split::Train, Split::Val, Split::Train]
        );
        assert!(parse_chairs_split("1\n3\n").is_err());
    }
}
