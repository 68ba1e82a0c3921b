//! A plain RAFT started from torchvision's or princeton-vl's weights is written back in that
//! layout (`TRAIN.SAVE_LAYOUT = auto`, `src/nets/raft/layout.rs`): the checkpoint holds exactly
//! the official state_dict's names, shapes and dtypes (`tests/fixtures/raft_layouts.json`,
//! `scripts/fixtures/make_raft_layout_fixtures.py`: torchvision's `raft_large` / `raft_small`,
//! princeton-vl's `nn.DataParallel(RAFT(args))`, full and small), read back it gives the
//! official flow (`raft_layout_flows.safetensors`), the layout survives `--resume`, and a bad
//! `TRAIN.SAVE_LAYOUT` is one line naming the option.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use focusflow::autograd::params::{read_safetensors, write_safetensors, StoredTensor};
use focusflow::autograd::Tape;
use focusflow::data::synthetic::{write_chairs, SynthConfig};
use focusflow::nets::raft::layout::RaftLayout;
use focusflow::train::checkpoint;
use focusflow::train::config::Config;
use focusflow::train::model::{as4, FlowModel};
use focusflow::train::trainer::{train, TrainOptions};
use ndarray::{s, ArrayD, IxDyn};

use crate::fixture::float;
use crate::focusraft_small_parity::{max_abs, replicate};
use crate::gen::{gen_tensor, meta};
use crate::official_checkpoints::{first_difference, listing_of, save, Listing};

/// The fixture keys: (key, MODEL.SMALL, the layout).
const CASES: [(&str, bool, RaftLayout); 4] = [
    ("torchvision-raft_large", false, RaftLayout::Torchvision),
    ("torchvision-raft_small", true, RaftLayout::Torchvision),
    ("princeton-vl-raft", false, RaftLayout::PrincetonVl),
    ("princeton-vl-raft-small", true, RaftLayout::PrincetonVl),
];

fn fixtures() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn tmp(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("focusflow_layouts_{tag}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn official(key: &str) -> Listing {
    crate::official_checkpoints::official("raft_layouts.json", key)
}

fn assert_same(got: &Listing, want: &Listing, what: &str) {
    assert!(got == want, "{what}: {}", first_difference(got, want));
}

/// The official model's whole state_dict as the fixture script filled it: every name of the
/// listing, generated weights (a shortcut norm's second name gets its first name's tensor),
/// `num_batches_tracked` 0.
fn official_weights(key: &str) -> BTreeMap<String, StoredTensor> {
    let f = read_safetensors(&fixtures().join("raft_layout_flows.safetensors")).expect("flows");
    let generated: BTreeMap<String, Vec<usize>> =
        meta::<Vec<(String, Vec<usize>)>>(&f, &format!("generated.{key}"))
            .into_iter()
            .collect();
    official(key)
        .into_iter()
        .map(|(name, (shape, dtype))| {
            if dtype == "int64" {
                return (name, StoredTensor::I64(ArrayD::zeros(IxDyn(&shape))));
            }
            let bare = name.strip_prefix("module.").unwrap_or(&name);
            let source = [".norm3.", ".norm4."]
                .iter()
                .map(|n| bare.replacen(".downsample.1.", n, 1))
                .chain([bare.to_string()])
                .find(|n| generated.get(n) == Some(&shape))
                .unwrap_or_else(|| panic!("{key}: {name} was not generated"));
            (name, StoredTensor::F32(gen_tensor(&source, &shape)))
        })
        .collect()
}

fn raft_config(small: bool) -> Config {
    let mut c = Config::default();
    c.model.small = small;
    c
}

/// Each layout: weights the official model saved, loaded as `MODEL.LOAD_MODULE` loads them,
/// are written back under exactly the official names and shapes; the written file read back
/// gives the same tensors and the official flow (within 1e-3 px of the float64 reference;
/// frames 121 x 122 padded to 128 x 128 as `focusflow infer` does, 12 iterations).
#[test]
fn each_layout_is_written_back_as_loaded_with_the_official_flow() {
    let dir = tmp("flow");
    let flows = read_safetensors(&fixtures().join("raft_layout_flows.safetensors")).expect("fx");
    for (key, small, layout) in CASES {
        let start = dir.join(format!("{key}.safetensors"));
        write_safetensors(&start, &official_weights(key), &BTreeMap::new()).expect("write");
        let model = FlowModel::from_config(&raft_config(small)).expect("model");
        assert_eq!(model.save_layout(), RaftLayout::FocusFlow, "from scratch");
        model.load(&start, false).expect("LOAD_MODULE");
        assert_eq!(model.save_layout(), layout, "{key}");
        let written = save(&model, &dir.join(key));
        assert_same(&listing_of(&written), &official(key), key);

        let back = FlowModel::from_config(&{
            let mut c = raft_config(small);
            c.global.seed = 77;
            c
        })
        .expect("model");
        back.load(&written, true).expect("strict read-back");
        assert_eq!(back.store.state_dict(), model.store.state_dict(), "{key}");
        assert_eq!(back.save_layout(), layout, "{key}: detected again");

        let p = |k: &str| as4(replicate(&float(&flows, k), [3, 3, 3, 4]));
        let tape = Tape::no_grad();
        let ctx = back.store.ctx(&tape, false);
        let pred = back
            .predict(&ctx, &p("image1"), &p("image2"), None, 12)
            .expect("predict");
        let last = pred.flows.last().expect("a flow").value();
        let cropped = last.slice(s![.., .., 3..124, 3..125]).to_owned().into_dyn();
        let d = max_abs(&cropped, &float(&flows, &format!("flow.{key}")));
        eprintln!("{key}: written and read back, max |d| {d:.3e} px");
        assert!(d <= 1e-3, "{key}: {d:e} px");
    }
    std::fs::remove_dir_all(&dir).ok();
}

fn train_config(root: &Path) -> Config {
    let text = format!(
        "[TRAIN]\nDATA_ROOT = {root:?}\nNUM_STEPS = 3\nBATCH_SIZE = 1\nIMAGE_SIZE = [32, 48]\n\
         CHECKPOINT_FREQ = 1\n[MODEL]\nNAME = \"raft\"\nSMALL = true\nITERS = 2\n\
         [CRITERION]\nVAL_DATASET = []\n"
    );
    Config::parse(&text, Path::new("test.toml"), &[]).expect("config")
}

fn run(config: &Config, dir: &Path, resume: bool, max: Option<usize>) {
    let opts = TrainOptions {
        run: dir,
        resume,
        progress: false,
        max_steps_now: max,
    };
    train(config, &opts).expect("train");
}

fn latest_weights(dir: &Path) -> PathBuf {
    checkpoint::latest(dir)
        .expect("latest")
        .expect("a checkpoint")
        .join("weights.safetensors")
}

/// `focusflow train` from each small layout (`LOAD_MODULE`), interrupted after 2 steps and
/// resumed: both checkpoints carry the start's layout; one written from scratch with
/// `SAVE_LAYOUT = torchvision` is torchvision's, with `auto` FocusFlow's. Each file read back
/// and written again is the same tensors under the same names.
#[test]
fn training_keeps_the_layout_across_resume() {
    let root = tmp("train");
    let data = root.join("data");
    let synth = SynthConfig {
        pairs: 6,
        height: 32,
        width: 48,
        seed: 3,
        val_fraction: 0.0,
    };
    write_chairs(&data, &synth).expect("chairs");
    // (run, LOAD_MODULE, SAVE_LAYOUT, the listing every checkpoint must have)
    let mut cases: Vec<(String, String, &str, Listing)> = Vec::new();
    for (key, _, _) in CASES.iter().filter(|c| c.1) {
        let start = root.join(format!("{key}.safetensors"));
        write_safetensors(&start, &official_weights(key), &BTreeMap::new()).expect("write");
        let start = start.display().to_string();
        cases.push((key.to_string(), start, "auto", official(key)));
    }
    let tv = official("torchvision-raft_small");
    cases.push((
        "scratch-torchvision".into(),
        String::new(),
        "torchvision",
        tv,
    ));
    // from scratch: FF_RAFT_FUSION's names (tests/fixtures/official_state_dicts.json)
    let ff = crate::official_checkpoints::official("official_state_dicts.json", "raft-small");
    cases.push(("scratch-auto".into(), String::new(), "auto", ff));
    for (tag, load, layout, want) in cases {
        let mut config = train_config(&data);
        config.model.load_module = load;
        config.train.save_layout = layout.into();
        let dir = root.join(&tag);
        run(&config, &dir, false, Some(2));
        assert_same(
            &listing_of(&latest_weights(&dir)),
            &want,
            &format!("{tag}, step 2"),
        );
        run(&config, &dir, true, None);
        let last = latest_weights(&dir);
        assert!(
            last.to_string_lossy().contains("ckpt-00000003"),
            "{tag}: resumed to 3"
        );
        assert_same(&listing_of(&last), &want, &format!("{tag}, resumed"));

        let back = FlowModel::from_config(&config).expect("model");
        back.load(&last, true).expect("read back");
        let again = save(&back, &root.join(format!("{tag}-again")));
        assert_eq!(
            read_safetensors(&again).expect("again").tensors,
            read_safetensors(&last).expect("last").tensors,
            "{tag}: read back and written again"
        );
    }
    std::fs::remove_dir_all(&root).ok();
}

/// A bad `TRAIN.SAVE_LAYOUT` is one line naming the option and its values; a layout without a
/// module for the model (torchvision's RAFT for FocusRAFT) is one line naming both.
#[test]
fn bad_save_layouts_are_one_line_errors() {
    let e = Config::parse(
        "[TRAIN]\nSAVE_LAYOUT = \"pytorch\"\n",
        Path::new("x.toml"),
        &[],
    )
    .unwrap_err()
    .to_string();
    assert!(!e.contains('\n'), "{e}");
    assert!(
        e.starts_with("x.toml: ")
            && e.contains("TRAIN.SAVE_LAYOUT = \"pytorch\"")
            && e.contains("\"auto\", \"focusflow\", \"torchvision\", \"princeton-vl\""),
        "{e}"
    );
    for (name, layout) in [("focusraft", "torchvision"), ("pwcnet", "princeton-vl")] {
        let mut c = Config::default();
        c.model.name = name.into();
        c.train.save_layout = layout.into();
        let e = format!("{:#}", FlowModel::from_config(&c).err().expect("refused"));
        assert!(!e.contains('\n'), "{e}");
        assert!(
            e.contains(&format!("TRAIN.SAVE_LAYOUT = {layout}")) && e.contains(name),
            "{e}"
        );
        c.train.save_layout = "focusflow".into();
        assert!(FlowModel::from_config(&c).is_ok(), "{name}: focusflow fits");
    }
}
