"""Writes configs/official/<path>.toml, one TOML twin per official YAML, from
tests/fixtures/official_configs.json (scripts/official_configs_json.py). Every official key
becomes the crate's key with the official value, or a comment saying why it has none here;
tests/integration/config_twins.rs checks the result. Run from the crate root:
    python3 scripts/official_twins.py
"""
import json
import pathlib

FIXTURE = pathlib.Path("tests/fixtures/official_configs.json")
OUT = pathlib.Path("configs/official")
SECTIONS = ["GLOBAL", "TRAIN", "MODEL", "CRITERION", "OPTIMIZER", "SCHEDULER"]
# official key -> the crate's keys holding its value
ALIASES = {
    "MODEL.ALT_CORR": ["MODEL.ALTERNATE_CORR"],
    "MODEL.MASK_MODAL": ["TRAIN.MASK_MODAL"],
    "MODEL.MASK_CHANNEL": ["TRAIN.MASK_CHANNEL"],
    "MODEL.MASK_DILATE": ["TRAIN.MASK_DILATE"],
    "MODEL.dropout": ["MODEL.DROPOUT"],
    "MODEL.decoder_depth": ["MODEL.ITERS"],
    "MODEL.cnet": ["MODEL.ENCODER"],
    "MODEL.fnet": ["MODEL.ENCODER"],
    "TRAINER.canonical_lr": ["OPTIMIZER.LR", "SCHEDULER.LR"],
    "TRAINER.adamw_decay": ["OPTIMIZER.WEIGHT_DECAY"],
    "TRAINER.epsilon": ["OPTIMIZER.EPSILON"],
    "TRAINER.clip": ["TRAIN.CLIP"],
    "TRAINER.num_steps": ["TRAIN.NUM_STEPS"],
    "TRAINER.anneal_strategy": ["SCHEDULER.ANNEAL_STRATEGY"],
}
# official keys loading weights, first non-null wins (the official code loads PRETRAIN strictly,
# then LOAD_MODULE / load_former non-strictly over it; here one non-strict load)
LOADERS = ["MODEL.LOAD_MODULE", "MODEL.load_former", "MODEL.PRETRAIN", "TRAIN.PRETRAIN", "MODEL.pretrain_model"]
WHY = {
    "GLOBAL.MIXED_PRECISION": "CUDA autocast; not on CPU, where everything runs in f32",
    "GLOBAL.CUDNN_ENABLED": "CUDA only",
    "GLOBAL.ALLOW_TF32": "CUDA only (TF32 matmuls on the GPU); the CPU computes in f32",
    "GLOBAL.NUM_THREADS": "torch's CPU threads; here rayon's (RAYON_NUM_THREADS)",
    "GLOBAL.NUM_WORKERS": "DataLoader worker processes; data loads in-process here",
    "TRAIN.RESTORE_CHECKPOINT": "resume with `focusflow train --resume` instead",
    "TRAIN.SEPARATE_LR": "one learning rate for every parameter (the official false)",
    "MODEL.FUSION_CHANNEL": "unused (read by the official attention / conv fusions, ABANDON_FNET)",
    "MODEL.ABANDON_FNET": "the feature encoder is always kept (the official false)",
    "MODEL.critical_params": "names the official run folder only",
    "MODEL.pretrain": "timm's ImageNet Twins-SVT weights are not downloaded; MODEL.LOAD_MODULE loads a checkpoint",
    "TRAINER.scheduler": "always OneCycleLR here",
    "TRAINER.optimizer": "always AdamW here",
}
FLOWFORMER_FIXED = "built into src/nets/flowformer (FlowFormerConfig::official)"
NULL_WHY = {
    "TRAIN.LOSS_Q": "read only when LOSS_MODE = ft; the crate's default stays",
    "TRAIN.LOSS_EPSILON": "read only when LOSS_MODE = ft; the crate's default stays",
    "TRAIN.KERNEL_SIZE": "not read by this MASK_MODAL; the crate's default stays",
    "TRAIN.MASK_DILATE": "not read by this MASK_MODAL; the crate's default stays",
    "TRAIN.KERNEL_SIGMA": "not read by this MASK_MODAL; the crate's default stays",
    "MODEL.FUSION_TYPE": "no fusion in this model; the crate's default stays (unused)",
}


def toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml(x) for x in v) + "]"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def yaml_text(v):
    return "null" if v is None else toml(v).replace('"', "")


def model_name(path, flat):
    host = {"ff-raft": "raft", "ff-pwcnet": "pwcnet", "ff-flowformer": "flowformer"}[path.split("/")[0]]
    if flat.get("MODEL.FUSION") != "parallel":
        return host
    return "focuspwc" if host == "pwcnet" else "focus" + host


def twin(path, flat, commit):
    lines = {s: [] for s in SECTIONS}
    notes = {s: [] for s in SECTIONS}
    family = path.split("/")[0]

    def put(key, value, comment=None):
        section, name = key.split(".")
        lines[section].append(f"{name} = {toml(value)}" + (f"  # {comment}" if comment else ""))

    def note(key, text):
        section, name = key.split(".")
        section = section if section in SECTIONS else "SCHEDULER"
        notes[section].append(f"# {key.split('.')[0]}.{name} = {yaml_text(flat[key])}: {text}")

    loader = next((k for k in LOADERS if flat.get(k) is not None), None)
    for key in sorted(flat, key=lambda k: (SECTIONS.index(k.split(".")[0]) if k.split(".")[0] in SECTIONS else 9, k)):
        value = flat[key]
        if key in LOADERS:
            if key == loader:
                if key != "MODEL.LOAD_MODULE":
                    note(key, "MODEL.LOAD_MODULE")
            elif value is not None:
                note(key, f"NOT LOADED (one weights file per run; {loader} is)")
            continue
        if key == "MODEL.FUSION":
            note(key, f"MODEL.NAME = {model_name(path, flat)!r}")
            continue
        if key in WHY:
            note(key, WHY[key])
            continue
        if key.startswith("MODEL.") and key.split(".")[1].islower() and key not in ALIASES:
            note(key, FLOWFORMER_FIXED)
            continue
        if value is None:
            note(key, NULL_WHY[key])
            continue
        for target in ALIASES.get(key, [key]):
            if any(line.startswith(target.split(".")[1] + " =") for line in lines[target.split(".")[0]]):
                continue
            put(target, value, f"official {key}" if target != key else None)

    # the crate's own keys (absent from the official YAMLs)
    put("TRAIN.DATA_ROOT", "data", "ours")
    put("TRAIN.VAL_FREQ", 5000, "ours: the official train.py's VAL_FREQ")
    put("TRAIN.CHECKPOINT_FREQ", 5000, "ours: the official train.py saves at each validation")
    put("MODEL.NAME", model_name(path, flat), "ours: the official folder and MODEL.FUSION")
    if family == "ff-flowformer" and flat.get("MODEL.FUSION") == "parallel":
        put("MODEL.FUSION_TYPE", "1x1conv", "ours: ff-flowformer's encoders.py hard-codes 1x1conv")
    if family == "ff-pwcnet":
        put("MODEL.PWC_CONVENTION", "official", "ours: RGB 0..255 and flow in pixels, as ff-pwcnet")
    put("MODEL.LOAD_MODULE", flat[loader] if loader else "",
        f"official {loader}" if loader else "official: none")
    put("CRITERION.VAL_MASKS", [flat["TRAIN.MASK_TYPE"]], "ours: key-point EPE of the training detector")
    put("SCHEDULER.PCT_START", 0.05, "ours: hard-coded in the official train.py")
    if "TRAINER.anneal_strategy" not in flat:
        put("SCHEDULER.ANNEAL_STRATEGY", "linear", "ours: hard-coded in the official train.py")
    put("SCHEDULER.EXTRA_STEPS", 100, "ours: the official OneCycleLR runs NUM_STEPS + 100")

    out = [
        f"# official: {path}",
        f"# Twin of FocusFlow_official@{commit[:7]} (configs/README.md): each key the crate has holds",
        "# the official value; '# SECTION.KEY = value: why' stands for each official key it lacks.",
        "# Of CRITERION.VAL_DATASET only chairs is validated while training (sintel, kitti: eval).",
    ]
    if "xxx.pth" in flat.values():
        out.append("# 'xxx.pth' is the official placeholder for an earlier stage's checkpoint.")
    for s in SECTIONS:
        out += ["", f"[{s}]"] + lines[s] + notes[s]
    return "\n".join(out) + "\n"


def main():
    data = json.loads(FIXTURE.read_text(encoding="utf-8"))
    for path, flat in data["configs"].items():
        dest = OUT / pathlib.Path(path).with_suffix(".toml")
        dest.parent.mkdir(parents=True, exist_ok=True)
        dest.write_text(twin(path, flat, data["commit"]), encoding="utf-8")
    print(f"{len(data['configs'])} twins in {OUT}")


if __name__ == "__main__":
    main()
