//! The one-line explanation of a strict load's mismatch ([`explain`], used by
//! `FlowModel::load_strict`) when the weights belong to another model: how many tensors are
//! missing or unexpected, one name of each, and which config the weights look like (a plain
//! network's weights lack the FocusFlow condition branch `mask_*` and fusion units; FocusFlow
//! weights carry them). `refusal`: why a non-strict load (`MODEL.LOAD_MODULE`) is refused.

use std::path::Path;

use crate::autograd::params::LoadReport;

/// Names only a FocusFlow model (CCE: condition encoder and fusion units) has.
fn is_focus_only(name: &str) -> bool {
    name.split('.')
        .any(|part| part.starts_with("mask_") || part.starts_with("fusion"))
}

/// The `MODEL.NAME` of the plain network of a FocusFlow model and vice versa
/// (`focusraft` <-> `raft`, `focuspwc` <-> `pwcnet`). Under `MODEL.SMALL = true` the plain
/// RAFT-small's tensors fit `focusraft-small-narrow` (same encoders), not the official
/// FocusRAFT-small (full-width encoders), so the two are each other's counterparts.
fn counterpart(model: &str) -> String {
    match model {
        "focusraft-small-narrow" => return "raft".into(),
        "raft-small" => return "focusraft-small-narrow".into(),
        _ => {}
    }
    let base = model.trim_end_matches("-small");
    match base {
        "pwcnet" => "focuspwc".into(),
        "focuspwc" => "pwcnet".into(),
        b => match b.strip_prefix("focus") {
            Some(plain) => plain.into(),
            None => format!("focus{b}"),
        },
    }
}

/// The one-line explanation of a strict-load mismatch.
pub fn explain(r: &LoadReport, model: &str, path: &Path) -> String {
    let first = |v: &[String]| {
        v.first()
            .map(|n| format!(" (e.g. `{n}`)"))
            .unwrap_or_default()
    };
    let mut s = format!(
        "{}: weights do not fit `{model}`: {} tensors missing{}, {} unexpected{}",
        path.display(),
        r.missing.len(),
        first(&r.missing),
        r.unexpected.len(),
        first(&r.unexpected)
    );
    if let Some(m) = r.shape_mismatch.first() {
        s += &format!(
            ", {} of another shape (e.g. `{}`: model {:?}, file {:?})",
            r.shape_mismatch.len(),
            m.name,
            m.expected,
            m.found
        );
    }
    let focus_model = model.starts_with("focus");
    // the other model's weights fit but for the branch only when no shape differs
    let fits = r.shape_mismatch.is_empty();
    let lacks_branch = fits && !r.missing.is_empty() && r.missing.iter().all(|n| is_focus_only(n));
    let has_branch =
        fits && !r.unexpected.is_empty() && r.unexpected.iter().all(|n| is_focus_only(n));
    s += &if focus_model && lacks_branch && r.unexpected.is_empty() {
        format!(
            "; these are weights of the plain network (no key-point branch): fix: evaluate them \
             with MODEL.NAME = \"{}\", or give weights trained as `{model}`",
            counterpart(model)
        )
    } else if !focus_model && has_branch && r.missing.is_empty() {
        format!(
            "; these are FocusFlow weights (they carry the key-point branch): fix: evaluate them \
             with MODEL.NAME = \"{}\", or give weights trained as `{model}`",
            counterpart(model)
        )
    } else {
        "; fix: use the config the weights were trained with (MODEL.NAME, MODEL.SMALL, \
         MODEL.FUSION_TYPE, TRAIN.MASK_CHANNEL)"
            .to_string()
    };
    s
}

/// Why a non-strict load is refused: tensors of another shape or type (the first three named,
/// with both shapes), no tensor of the file fitting the model, or names that are neither the
/// model's nor a FocusFlow branch's (a plain network takes the shared part of FocusFlow
/// weights, as the official `strict=False` does; any other unknown name means another layout).
/// `None`: the load stands.
pub(crate) fn refusal(r: &LoadReport) -> Option<String> {
    let first = |v: &[String]| {
        let shown: Vec<String> = v.iter().take(3).map(|n| format!("`{n}`")).collect();
        let more = v.len().saturating_sub(3);
        shown.join(", ")
            + &if more > 0 {
                format!(" and {more} more")
            } else {
                String::new()
            }
    };
    if !r.shape_mismatch.is_empty() {
        let shown: Vec<String> = r
            .shape_mismatch
            .iter()
            .take(3)
            .map(|m| format!("`{}`: model {:?}, file {:?}", m.name, m.expected, m.found))
            .collect();
        return Some(format!(
            "{} tensors of another shape, first {}",
            r.shape_mismatch.len(),
            shown.join(", ")
        ));
    }
    if !r.dtype_mismatch.is_empty() {
        return Some(format!(
            "{} tensors integer in one and float in the other: {}",
            r.dtype_mismatch.len(),
            first(&r.dtype_mismatch)
        ));
    }
    if r.loaded == 0 {
        return Some(format!(
            "no tensor of the file is the model's: file has {}, model needs {}",
            first(&r.unexpected),
            first(&r.missing)
        ));
    }
    let foreign: Vec<String> = r
        .unexpected
        .iter()
        .filter(|n| !is_focus_only(n))
        .cloned()
        .collect();
    if !foreign.is_empty() {
        return Some(format!(
            "{} names the model does not have: {}",
            foreign.len(),
            first(&foreign)
        ));
    }
    None
}
