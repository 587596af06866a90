"""params.yaml is validated on load: typos and out-of-range values stop with the key's name."""
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from socialwm.config import ParamsError, build, load_params, to_dict
from socialwm.pipeline import stamp_text, write_stamps
from socialwm.sections import section_types

ROOT = Path(__file__).resolve().parent.parent


def _write(tmp_path, mutate):
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    mutate(raw)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize("profile", ["test", "default", "paper"])
def test_every_profile_loads(profile):
    params = load_params(ROOT / "params.yaml", profile)
    assert set(params) >= {"sim", "collect", "encoder", "encode_cache"}


def test_profile_overrides_base_values():
    test, default = load_params(ROOT / "params.yaml", "test"), load_params(ROOT / "params.yaml", "default")
    assert test["collect"].train_episodes < default["collect"].train_episodes
    assert test["sim"].camera.width < default["sim"].camera.width
    assert test["sim"].robot == default["sim"].robot  # untouched sections inherit the base


def test_mistyped_key_is_named_with_a_suggestion(tmp_path):
    path = _write(tmp_path, lambda r: r["collect"].__setitem__("train_episods", 3))
    with pytest.raises(ParamsError, match=r"collect\.train_episods.*did you mean 'train_episodes'"):
        load_params(path, "default")


def test_mistyped_nested_key_in_a_profile_is_named(tmp_path):
    path = _write(tmp_path, lambda r: r["profiles"]["test"]["sim"]["camera"].__setitem__("widht", 3))
    with pytest.raises(ParamsError, match=r"sim\.camera\.widht"):
        load_params(path, "test")


def test_unknown_section_and_profile(tmp_path):
    path = _write(tmp_path, lambda r: r.__setitem__("colect", {}))
    with pytest.raises(ParamsError, match="colect"):
        load_params(path, "default")
    with pytest.raises(ParamsError, match="unknown profile 'papr'"):
        load_params(ROOT / "params.yaml", "papr")


@pytest.mark.parametrize("section,key,value,message", [
    ("collect", "train_episodes", -5, r"collect\.train_episodes' must be >= 1"),
    ("collect", "jpeg_quality", 101, r"collect\.jpeg_quality' must be <= 100"),
    ("encoder", "name", "resnet", r"encoder\.name' must be one of"),
    ("collect", "workers", 1.5, r"collect\.workers' must be an integer"),
])
def test_out_of_range_values_are_named(tmp_path, section, key, value, message):
    path = _write(tmp_path, lambda r: r[section].__setitem__(key, value))
    with pytest.raises(ParamsError, match=message):
        load_params(path, "default")


def test_more_image_goal_episodes_than_episodes_is_refused(tmp_path):
    path = _write(tmp_path, lambda r: r["profiles"]["default"]["eval"].update(episodes=10, image_episodes=20))
    with pytest.raises(ParamsError, match=r"'eval'.*image_episodes \(20\) must not exceed episodes \(10\)"):
        load_params(path, "default")


def test_stamp_changes_only_for_the_edited_section(tmp_path):
    stamps = tmp_path / "stamps"
    assert set(write_stamps(ROOT / "params.yaml", "test", stamps)) >= {"collect", "encode_cache"}
    assert write_stamps(ROOT / "params.yaml", "test", stamps) == []  # nothing changed: nothing touched
    edited = _write(tmp_path, lambda r: r["encode_cache"].__setitem__("num_threads", 1))
    assert write_stamps(edited, "test", stamps) == ["encode_cache"]
    assert '"num_threads": 1' in stamp_text(edited, "test", "encode_cache")


def test_loading_params_imports_no_torch():
    """Parsing params.yaml (every profile) stays light: no section's config module pulls in torch."""
    code = ("import sys\nfrom socialwm.config import PROFILES, load_params\n"
            "for p in PROFILES:\n    load_params('params.yaml', p)\n"
            "print(sorted(m for m in ('torch', 'torchvision', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_params_yaml_base_values_are_the_dataclass_defaults():
    """One default per field: every base value in params.yaml equals its dataclass field's default."""
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    raw.pop("profiles")

    def differences(yaml_value, default, where):
        if isinstance(yaml_value, dict):
            return [d for key in yaml_value for d in differences(yaml_value[key], default[key], f"{where}.{key}")]
        return [] if yaml_value == default else [f"{where}: params.yaml {yaml_value!r}, dataclass {default!r}"]

    problems = [d for name, cls in section_types().items()
                for d in differences(to_dict(build(cls, raw.get(name), name)), to_dict(cls()), name)]
    assert not problems, "\n".join(problems)
