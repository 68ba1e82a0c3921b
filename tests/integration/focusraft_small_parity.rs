//! Parity of `focusraft-small` (`MODEL.SMALL = true`) with the official FocusRAFT-small
//! (`FF_RAFT_FUSION(use_fusion='parallel', raft_small=True, fuse_cnet=True)`), on fixtures
//! made by `scripts/fixtures/make_focusraft_small_fixtures.py`: generated weights (see
//! [`crate::gen`]), 130x150 frames padded by the official `InputPadder` to 136x152, 12
//! iterations, a float64 reference.

use std::collections::BTreeMap;
use std::path::PathBuf;

use focusflow::autograd::params::SafetensorsFile;
use focusflow::autograd::params::{read_safetensors, write_safetensors, ParamStore};
use focusflow::autograd::Tape;
use focusflow::data::io::image::write_png_rgb;
use focusflow::nets::raft::weights::load_state_dict;
use focusflow::nets::raft::{Raft, RaftConfig, RaftInput};
use ndarray::{s, Array3, ArrayD, Axis, IxDyn};

use crate::fixture::{fixture_png, float, pair_infer_args};
use crate::gen::{generated_for, meta};

const FUSIONS: [&str; 5] = ["1x1conv", "1x1conv-unidirection", "concat", "SA", "CA"];

fn fixture(fusion: &str) -> SafetensorsFile {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!(
        "tests/fixtures/focusraft_small_{fusion}.safetensors"
    ));
    read_safetensors(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn config(fusion: &str) -> RaftConfig {
    RaftConfig::by_name("focusraft-small", fusion.parse().expect("fusion"), true)
        .expect("focusraft-small")
}

/// `[1, C, H, W]` padded by edge replication as `F.pad(x, [left, right, top, bottom],
/// mode='replicate')`.
pub(crate) fn replicate(x: &ArrayD<f32>, [left, right, top, bottom]: [usize; 4]) -> ArrayD<f32> {
    let (c, h, w) = (x.shape()[1], x.shape()[2], x.shape()[3]);
    ArrayD::from_shape_fn(IxDyn(&[1, c, h + top + bottom, w + left + right]), |ix| {
        let y = (ix[2] as isize - top as isize).clamp(0, h as isize - 1) as usize;
        let xx = (ix[3] as isize - left as isize).clamp(0, w as isize - 1) as usize;
        x[[0, ix[1], y, xx]]
    })
}

pub(crate) fn max_abs(a: &ArrayD<f32>, b: &ArrayD<f32>) -> f64 {
    assert_eq!(a.shape(), b.shape());
    a.iter()
        .zip(b)
        .fold(0.0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()))
}

/// Every fusion type: the official parameter count, and the flow of every iteration (1/8
/// grid) and the final upsampled flow cropped back within 1e-3 px of the float64 reference.
#[test]
fn focusraft_small_matches_the_official_code() {
    for fusion in FUSIONS {
        let f = fixture(fusion);
        let cfg = config(fusion);
        let store = ParamStore::<f32>::new(1);
        let raft = Raft::new(&store.root(), cfg.clone());
        assert_eq!(
            store.num_params(),
            meta::<usize>(&f, "num_params"),
            "{fusion}: parameter count"
        );
        let weights = generated_for(&f, &store.names());
        let report = load_state_dict(&store, &cfg, weights, "fixture").expect("load");
        assert!(report.is_clean(), "{fusion}: {report}");
        let pad: [usize; 4] = meta(&f, "pad");
        let tape = Tape::no_grad();
        let ctx = store.ctx(&tape, false);
        let input = RaftInput {
            image1: replicate(&float(&f, "image1"), pad),
            image2: replicate(&float(&f, "image2"), pad),
            mask1: Some(replicate(&float(&f, "mask1"), pad)),
            mask2: None,
            iters: 12,
            flow_init: None,
        };
        let out = raft.forward(&ctx, &input).expect("valid input");
        let lowres = float::<f32>(&f, "out.flow_lowres");
        for (i, fl) in out.lowres.iter().enumerate() {
            let want = lowres.index_axis(Axis(0), i).to_owned();
            let d = max_abs(fl.value(), &want);
            assert!(
                d <= 1e-3,
                "{fusion}: 1/8 flow of iteration {}: {d:e}",
                i + 1
            );
        }
        if fusion == "1x1conv" {
            for (key, got) in [("out.fmap1", &out.fmap1), ("out.context", &out.context)] {
                let want = float::<f32>(&f, key);
                let scale = want.iter().fold(1.0f64, |m, &v| m.max(v.abs() as f64));
                let d = max_abs(got.value(), &want);
                assert!(d <= 1e-4 * scale, "{fusion} {key}: {d:e} (scale {scale})");
            }
        }
        let last = out.predictions.last().expect("a prediction").value();
        let (h, w) = (last.shape()[2], last.shape()[3]);
        let cropped = last
            .slice(s![.., .., pad[2]..h - pad[3], pad[0]..w - pad[1]])
            .to_owned()
            .into_dyn();
        let d = max_abs(&cropped, &float(&f, "out.flow_up_last"));
        eprintln!("focusraft-small {fusion}: final flow max |d| {d:.3e} px");
        assert!(d <= 1e-3, "{fusion}: final flow {d:e} px");
    }
}

/// `focusflow infer --model focusraft-small --fusion CA` on official-named weights in a file,
/// PNG frames and mask of a size that is not a multiple of 8: the official flow.
#[test]
fn infer_cli_runs_official_focusraft_small_weights() {
    use focusflow::cli::infer::{run, InferArgs};
    use focusflow::data::io::flo::read_flo;

    let fusion = "CA";
    let f = fixture(fusion);
    let dir = std::env::temp_dir().join(format!("focusflow_ffsmall_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let store = ParamStore::<f32>::new(1);
    Raft::new(&store.root(), config(fusion));
    // the official state_dict names: the `flow_net.` prefix of FF_RAFT_FUSION
    let weights = generated_for(&f, &store.names());
    let path = dir.join("ffsmall.safetensors");
    write_safetensors(&path, &weights, &BTreeMap::new()).expect("write weights");
    let mask = float::<f32>(&f, "mask1");
    let (h, w) = (mask.shape()[2], mask.shape()[3]);
    let rgb = Array3::from_shape_fn((h, w, 3), |(y, x, _)| mask[[0, 0, y, x]] as u8);
    let mask_png = dir.join("mask1.png");
    write_png_rgb(&mask_png, &rgb.view()).expect("write mask");
    let args = InferArgs {
        fusion: fusion.into(),
        mask1: Some(mask_png),
        ..pair_infer_args(
            "focusraft-small",
            path,
            [
                fixture_png(&f, "image1", &dir),
                fixture_png(&f, "image2", &dir),
            ],
            dir.join("flow.flo"),
        )
    };
    run(&args).expect("infer");
    let flow = read_flo(&args.out).expect("read flo"); // [H, W, 2]
    let want = float::<f32>(&f, "out.flow_up_last")
        .index_axis(Axis(0), 0)
        .permuted_axes(IxDyn(&[1, 2, 0]))
        .to_owned();
    let d = max_abs(&flow.into_dyn(), &want);
    eprintln!("infer focusraft-small {fusion}: max |d| {d:.3e} px");
    assert!(d <= 1e-3, "infer: {d:e} px");
    std::fs::remove_dir_all(&dir).ok();
}
