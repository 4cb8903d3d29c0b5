"""Hostile or careless command lines: every one is a clear error naming the problem, exit
code 2, nothing written (not even into the current folder), before any rendering."""

import json
from pathlib import Path

from render_support import run_blender

BAD_CODE = r"""
import os, io, contextlib
os.chdir(CWD)
results = []
for name, args in CASES:
    out = os.path.join(BASE, name)
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = ext.cli_main([a.replace("{out}", out) for a in args])
    results.append([name, rc, os.path.exists(out), err.getvalue()[-400:]])
print(json.dumps({"results": results, "cwd": os.listdir(CWD)}))
"""


def test_bad_command_lines_exit_2_and_write_nothing(tmp_path, toy_official_folder):
    model = str(toy_official_folder)
    jobs = {
        "long_prefix": json.dumps({"samples": 2, "id_prefix": "x" * 240}),
        "huge_start": '{"samples": 2, "start_index": 1' + "0" * 250 + "}",
        "huge_start_float": '{"samples": 2, "start_index": 1e250}',
        "samples_1e12": '{"samples": 1e12}',
        "samples_int_1e12": '{"samples": 1000000000000}',
        "digits_5000": '{"samples": 1' + "0" * 5000 + "}",
        "deep": '{"samples": ' + "[" * 100000 + "]" * 100000 + "}",
        "nan": '{"samples": 2, "theta_scale": NaN}',
        "glob_prefix": json.dumps({"samples": 2, "id_prefix": "[x]"}),
        "tiny_cone_ok_but_bad_prefix": json.dumps({"samples": 2, "root_rotation_deg": 1e-6,
                                                   "id_prefix": "*"}),
    }
    cases = []
    for name, text in jobs.items():
        (tmp_path / f"{name}.json").write_text(text)
        cases.append((name, ["batch", "--job", str(tmp_path / f"{name}.json"), "--out",
                             "{out}"]))
    (tmp_path / "digits.toml").write_text("samples = 1" + "0" * 5000 + "\n")
    cases.append(("toml_digits", ["batch", "--job", str(tmp_path / "digits.toml"), "--out",
                                  "{out}"]))
    good = tmp_path / "good.json"
    good.write_text(json.dumps({"samples": 1, "model": model, "resolution": [64, 64]}))
    cases += [
        ("batch_out_empty", ["batch", "--job", str(good), "--out", ""]),
        ("batch_model_missing", ["batch", "--job", str(good), "--out", "{out}", "--model",
                                 str(tmp_path / "nope")]),
    ]
    params = {"string_theta": {"theta": "1 2 3"}, "huge_beta": {"beta": [1e300]},
              "list": [1, 2]}
    for name, content in params.items():
        (tmp_path / f"p_{name}.json").write_text(json.dumps(content))
    (tmp_path / "p_deep.json").write_text("[" * 100000 + "]" * 100000)
    shipped = json.loads((Path(__file__).resolve().parents[1] / "render_presets"
                          / "preview.json").read_text())
    shipped["resolution"] = [65536, 65536]
    (tmp_path / "huge_preset.json").write_text(json.dumps(shipped))
    blend_dir = tmp_path / "scene.blend"
    blend_dir.mkdir()
    render = ["render", "--model", model, "--out", "{out}/x.png", "--resolution", "64", "64",
              "--samples", "1"]
    flags = {
        "margin_1": ["--margin", "1"], "margin_nan": ["--margin", "nan"],
        "focal_nan": ["--focal-mm", "nan"], "azimuth_nan": ["--azimuth", "nan"],
        "hdri_strength_nan": ["--hdri-strength", "nan"],
        "hdri_strength_neg": ["--hdri-strength", "-1"],
        "theta_1e300": ["--theta", "1e300"], "beta_1e300": ["--beta", "1e300"],
        "samples_1e12": ["--samples", "1e12"], "samples_big": ["--samples", "1000000000000"],
        "blend_dir": ["--blend", str(blend_dir)],
        "huge_preset": ["--preset", str(tmp_path / "huge_preset.json")],
        "resolution_huge": ["--resolution", "65536", "65536"],
    }
    for name in list(params) + ["deep"]:
        flags[f"params_{name}"] = ["--params", str(tmp_path / f"p_{name}.json")]
    for name, extra in flags.items():
        cases.append((f"render_{name}", render + extra))
    cases.append(("render_out_empty", ["render", "--model", model, "--out", ""]))
    base = tmp_path / "outs"
    base.mkdir()
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    code = (f"CASES = {cases!r}\nBASE = {str(base)!r}\nCWD = {str(cwd)!r}\n" + BAD_CODE)
    res, data = run_blender(code)
    assert data is not None, res.stdout[-2000:] + res.stderr[-2000:]
    bad = [(name, rc, exists, err) for name, rc, exists, err in data["results"]
           if rc != 2 or exists or "error:" not in err or "Traceback" in err]
    assert bad == []
    assert list(base.iterdir()) == [] and data["cwd"] == []
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())
    messages = {name: err for name, _, _, err in data["results"]}
    for name, words in (("long_prefix", "'id_prefix'"), ("huge_start", "'start_index'"),
                        ("samples_1e12", "'samples'"), ("digits_5000", "not valid JSON"),
                        ("toml_digits", "not valid TOML"), ("deep", "nested too deeply"),
                        ("batch_out_empty", "--out"), ("batch_model_missing", "'model'"),
                        ("render_margin_1", "--margin"), ("render_theta_1e300", "--theta"),
                        ("render_samples_1e12", "--samples"), ("render_blend_dir", "--blend"),
                        ("render_huge_preset", "'resolution'"),
                        ("render_params_string_theta", "'theta'"),
                        ("render_out_empty", "--out")):
        assert words in messages[name], (name, messages[name])
