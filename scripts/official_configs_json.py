"""Writes tests/fixtures/official_configs.json: the values of every official FocusFlow YAML
under core/models/{ff-raft,ff-pwcnet,ff-flowformer}/config, flattened to "SECTION.KEY", for the
test that checks the TOML twins in configs/official/ (tests/integration/config_twins.rs).

Run by developers only (needs PyYAML), from the crate root:
    git clone https://github.com/ZhonghuaYi/FocusFlow_official /tmp/FocusFlow_official
    python3 scripts/official_configs_json.py /tmp/FocusFlow_official
The checkout's HEAD commit is recorded in the JSON.
"""
import json
import pathlib
import subprocess
import sys

import yaml

FOLDERS = ["ff-raft/config", "ff-pwcnet/config", "ff-flowformer/config"]


def dump(data):
    """JSON with one official key per line (lists inline), so a diff shows the keys changed."""
    leaf = lambda v: json.dumps(v, ensure_ascii=False)
    lines = ["{"]
    for key in ("source", "commit", "root"):
        lines.append(f" {leaf(key)}: {leaf(data[key])},")
    lines.append(' "configs": {')
    names = sorted(data["configs"])
    for i, name in enumerate(names):
        flat = data["configs"][name]
        lines.append(f"  {leaf(name)}: {{")
        keys = sorted(flat)
        for j, key in enumerate(keys):
            lines.append(f"   {leaf(key)}: {leaf(flat[key])}" + ("," if j + 1 < len(keys) else ""))
        lines.append("  }" + ("," if i + 1 < len(names) else ""))
    lines += [" }", "}"]
    text = "\n".join(lines) + "\n"
    assert json.loads(text) == data
    return text


def main():
    repo = pathlib.Path(sys.argv[1])
    out = pathlib.Path(sys.argv[2] if len(sys.argv) > 2 else "tests/fixtures/official_configs.json")
    commit = subprocess.run(
        ["git", "-C", str(repo), "rev-parse", "HEAD"], check=True, capture_output=True, text=True
    ).stdout.strip()
    models = repo / "core" / "models"
    configs = {}
    for folder in FOLDERS:
        for path in sorted((models / folder).rglob("*.y*ml")):
            doc = yaml.safe_load(path.read_text(encoding="utf-8"))
            flat = {}
            for section, table in doc.items():
                for key, value in (table or {}).items():
                    flat[f"{section}.{key}"] = value
            configs[path.relative_to(models).as_posix()] = flat
    data = {
        "source": "https://github.com/ZhonghuaYi/FocusFlow_official",
        "commit": commit,
        "root": "core/models",
        "configs": configs,
    }
    out.write_text(dump(data), encoding="utf-8")
    print(f"{out}: {len(configs)} configs at {commit}")


if __name__ == "__main__":
    main()
