//! State-dict names: the store uses the official RAFT / FocusFlow names; this module maps
//! torchvision's RAFT names and the official checkpoints' variants onto them.
//!
//! - `module.` (DataParallel) and `flow_net.` (FocusFlow's `FF_RAFT_FUSION` wrapper) prefixes
//!   are stripped.
//! - The official blocks register their shortcut norm twice (`norm3` and `downsample.1` in a
//!   `ResidualBlock`, `norm4` and `downsample.1` in a `BottleneckBlock`); both load into the
//!   one stored tensor (`norm3` / `norm4`), and [`official_state_dict_names`] writes both back.
//! - torchvision names (detected by a `feature_encoder.`, `context_encoder.` or
//!   `mask_predictor.` key) are renamed by the table in [`from_torchvision`]; [`to_torchvision`]
//!   inverts it for writing a plain RAFT back in torchvision's layout (`layout`).

use super::update::GruKind;
use super::RaftConfig;
use crate::nets::layers::BlockKind;

/// Whether a state_dict uses torchvision's names.
pub fn is_torchvision<'a>(names: impl IntoIterator<Item = &'a str>) -> bool {
    names.into_iter().any(|n| {
        let n = strip_wrappers(n);
        n.starts_with("feature_encoder.")
            || n.starts_with("context_encoder.")
            || n.starts_with("mask_predictor.")
    })
}

/// Strips `module.` and `flow_net.` prefixes.
pub fn strip_wrappers(name: &str) -> &str {
    let mut n = name;
    loop {
        if let Some(r) = n.strip_prefix("module.") {
            n = r;
        } else if let Some(r) = n.strip_prefix("flow_net.") {
            n = r;
        } else {
            return n;
        }
    }
}

/// The block kind of the encoder a name belongs to.
fn block_of(cfg: &RaftConfig, name: &str) -> BlockKind {
    if name.starts_with("cnet.") {
        cfg.context.block
    } else {
        cfg.feature.block
    }
}

/// Replaces `.downsample.1.` by the block's own shortcut-norm name.
fn canonical_alias(cfg: &RaftConfig, name: String) -> String {
    if !name.contains(".downsample.1.") {
        return name;
    }
    let norm = match block_of(cfg, &name) {
        BlockKind::Residual => "norm3",
        BlockKind::Bottleneck => "norm4",
    };
    name.replacen(".downsample.1.", &format!(".{norm}."), 1)
}

/// One torchvision name -> the official name (before alias canonicalisation).
pub fn from_torchvision(cfg: &RaftConfig, name: &str) -> String {
    let sep = cfg.update.gru == GruKind::Separable;
    let mut parts: Vec<String> = name.split('.').map(str::to_string).collect();
    let rename = |p: &mut Vec<String>, i: usize, n: usize, new: &str| {
        p.splice(i..i + n, [new.to_string()]);
    };
    match parts[0].as_str() {
        "feature_encoder" | "context_encoder" => {
            parts[0] = if parts[0] == "feature_encoder" {
                "fnet"
            } else {
                "cnet"
            }
            .into();
            match parts[1].as_str() {
                // convnormrelu.0 -> conv1, convnormrelu.1 -> norm1
                "convnormrelu" => {
                    let new = if parts[2] == "0" { "conv1" } else { "norm1" };
                    rename(&mut parts, 1, 2, new);
                }
                "conv" => parts[1] = "conv2".into(),
                _ => {
                    // layerN.M.convnormreluK.{0,1} -> convK / normK
                    if let Some(k) = parts.get(3).and_then(|p| p.strip_prefix("convnormrelu")) {
                        let new = if parts[4] == "0" {
                            format!("conv{k}")
                        } else {
                            format!("norm{k}")
                        };
                        rename(&mut parts, 3, 2, &new);
                    }
                }
            }
        }
        "update_block" => match parts[1].as_str() {
            "motion_encoder" => {
                parts[1] = "encoder".into();
                let new = if let Some(k) = parts[2].strip_prefix("convcorr") {
                    format!("convc{k}")
                } else if let Some(k) = parts[2].strip_prefix("convflow") {
                    format!("convf{k}")
                } else {
                    parts[2].clone()
                };
                rename(&mut parts, 2, 2, &new); // drop the Conv2dNormActivation's `.0`
            }
            "recurrent_block" => {
                // recurrent_block.convgruK.convz -> gru.convzK (separable) / gru.convz
                let k = parts[2].trim_start_matches("convgru").to_string();
                let new = if sep {
                    format!("{}{k}", parts[3])
                } else {
                    parts[3].clone()
                };
                parts.splice(1..4, ["gru".to_string(), new]);
            }
            _ => {}
        },
        "mask_predictor" => {
            let idx = if parts[1] == "convrelu" { "0" } else { "2" };
            let tail: Vec<String> = parts[if parts[1] == "convrelu" { 3 } else { 2 }..].to_vec();
            parts = ["update_block", "mask", idx]
                .iter()
                .map(|s| s.to_string())
                .chain(tail)
                .collect();
        }
        _ => {}
    }
    parts.join(".")
}

/// One store (official) name -> torchvision's name: the inverse of [`from_torchvision`] on
/// plain RAFT and RAFT-small (`torchvision.models.optical_flow.raft_large` / `raft_small`),
/// used to write a run back in torchvision's layout. torchvision's blocks are
/// `Conv2dNormActivation`s (`.0` the conv, `.1` the norm), its shortcut norm exists once, as
/// `downsample.1`, and its `MaskPredictor` is `convrelu.0` + `conv`.
pub fn to_torchvision(cfg: &RaftConfig, name: &str) -> String {
    let parts: Vec<&str> = name.split('.').collect();
    let rest = |from: usize| parts[from..].join(".");
    match parts[..] {
        [enc @ ("fnet" | "cnet"), unit, ..] => {
            let enc = if enc == "fnet" {
                "feature_encoder"
            } else {
                "context_encoder"
            };
            match unit {
                "conv1" => format!("{enc}.convnormrelu.0.{}", rest(2)),
                "norm1" => format!("{enc}.convnormrelu.1.{}", rest(2)),
                "conv2" => format!("{enc}.conv.{}", rest(2)),
                layer if layer.starts_with("layer") && parts.len() > 4 => {
                    let shortcut = match block_of(cfg, name) {
                        BlockKind::Residual => "norm3",
                        BlockKind::Bottleneck => "norm4",
                    };
                    let block = format!("{enc}.{layer}.{}", parts[2]);
                    let sub = parts[3];
                    if sub == shortcut {
                        format!("{block}.downsample.1.{}", rest(4))
                    } else if let Some(k) = sub.strip_prefix("conv") {
                        format!("{block}.convnormrelu{k}.0.{}", rest(4))
                    } else if let Some(k) = sub.strip_prefix("norm") {
                        format!("{block}.convnormrelu{k}.1.{}", rest(4))
                    } else {
                        format!("{enc}.{}", rest(1)) // downsample.0, the shortcut conv
                    }
                }
                _ => format!("{enc}.{}", rest(1)),
            }
        }
        ["update_block", "encoder", conv, ..] => {
            let conv = if let Some(k) = conv.strip_prefix("convc") {
                format!("convcorr{k}")
            } else if let Some(k) = conv.strip_prefix("convf") {
                format!("convflow{k}")
            } else {
                conv.to_string()
            };
            format!("update_block.motion_encoder.{conv}.0.{}", rest(3))
        }
        ["update_block", "gru", conv, ..] => {
            // separable: gru.convz1 -> convgru1.convz; RAFT-small's single gru.convz -> convgru1
            let (gate, k) = match conv.find(|c: char| c.is_ascii_digit()) {
                Some(i) => (&conv[..i], &conv[i..]),
                None => (conv, "1"),
            };
            format!("update_block.recurrent_block.convgru{k}.{gate}.{}", rest(3))
        }
        ["update_block", "mask", "0", ..] => format!("mask_predictor.convrelu.0.{}", rest(3)),
        ["update_block", "mask", "2", ..] => format!("mask_predictor.conv.{}", rest(3)),
        _ => name.to_string(),
    }
}

/// The store name a file's tensor `name` loads into (official or torchvision naming).
pub fn store_name(cfg: &RaftConfig, name: &str, torchvision: bool) -> String {
    let n = strip_wrappers(name);
    let n = if torchvision {
        from_torchvision(cfg, n)
    } else {
        n.to_string()
    };
    canonical_alias(cfg, n)
}

/// Official state_dict names of a stored tensor: itself, plus `downsample.1.*` for a
/// shortcut norm (the official modules register it twice, so `load_state_dict(strict=True)`
/// expects both).
pub fn official_state_dict_names(cfg: &RaftConfig, name: &str) -> Vec<String> {
    let mut out = vec![name.to_string()];
    for (norm, kind) in [
        ("norm3", BlockKind::Residual),
        ("norm4", BlockKind::Bottleneck),
    ] {
        let pat = format!(".{norm}.");
        let in_layer = name.contains(".layer") || name.contains(".mask_layer");
        if in_layer && name.contains(&pat) && block_of(cfg, name) == kind {
            out.push(name.replacen(&pat, ".downsample.1.", 1));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn torchvision_table() {
        let big = RaftConfig::raft();
        let small = RaftConfig::raft_small();
        let cases = [
            (
                &big,
                "feature_encoder.convnormrelu.0.weight",
                "fnet.conv1.weight",
            ),
            (
                &big,
                "context_encoder.convnormrelu.1.running_var",
                "cnet.norm1.running_var",
            ),
            (
                &big,
                "context_encoder.layer2.0.convnormrelu2.1.bias",
                "cnet.layer2.0.norm2.bias",
            ),
            (
                &big,
                "context_encoder.layer2.0.downsample.1.weight",
                "cnet.layer2.0.norm3.weight",
            ),
            (
                &big,
                "feature_encoder.layer3.0.downsample.0.bias",
                "fnet.layer3.0.downsample.0.bias",
            ),
            (&big, "feature_encoder.conv.weight", "fnet.conv2.weight"),
            (
                &big,
                "update_block.motion_encoder.convcorr2.0.weight",
                "update_block.encoder.convc2.weight",
            ),
            (
                &big,
                "update_block.motion_encoder.convflow1.0.bias",
                "update_block.encoder.convf1.bias",
            ),
            (
                &big,
                "update_block.motion_encoder.conv.0.weight",
                "update_block.encoder.conv.weight",
            ),
            (
                &big,
                "update_block.recurrent_block.convgru2.convq.weight",
                "update_block.gru.convq2.weight",
            ),
            (
                &small,
                "update_block.recurrent_block.convgru1.convr.bias",
                "update_block.gru.convr.bias",
            ),
            (
                &big,
                "update_block.flow_head.conv2.weight",
                "update_block.flow_head.conv2.weight",
            ),
            (
                &big,
                "mask_predictor.convrelu.0.weight",
                "update_block.mask.0.weight",
            ),
            (&big, "mask_predictor.conv.bias", "update_block.mask.2.bias"),
            (
                &small,
                "context_encoder.layer2.0.downsample.1.weight",
                "cnet.layer2.0.norm4.weight",
            ),
            (
                &small,
                "feature_encoder.layer1.1.convnormrelu3.0.weight",
                "fnet.layer1.1.conv3.weight",
            ),
        ];
        for (cfg, tv, official) in cases {
            assert_eq!(store_name(cfg, tv, true), official, "{tv}");
            assert_eq!(to_torchvision(cfg, official), tv, "{official}: the inverse");
        }
        assert!(is_torchvision(["module.feature_encoder.conv.weight"]));
        assert!(!is_torchvision(["module.fnet.conv1.weight"]));
    }

    #[test]
    fn official_aliases_and_wrappers() {
        let big = RaftConfig::raft();
        assert_eq!(
            store_name(
                &big,
                "module.flow_net.cnet.layer2.0.downsample.1.running_mean",
                false
            ),
            "cnet.layer2.0.norm3.running_mean"
        );
        assert_eq!(
            official_state_dict_names(&big, "cnet.layer2.0.norm3.weight"),
            [
                "cnet.layer2.0.norm3.weight",
                "cnet.layer2.0.downsample.1.weight"
            ]
        );
        assert_eq!(
            official_state_dict_names(&big, "cnet.norm1.weight"),
            ["cnet.norm1.weight"]
        );
    }
}
