"""``tagloc dump-config``: the written YAML loads back as the same config."""

import yaml

from tagloc.cli import main
from tagloc.localizer import LocalizerConfig, preset_path


def test_defaults_and_preset_round_trip(tmp_path, capsys):
    assert main(["dump-config"]) == 0
    text = capsys.readouterr().out
    assert LocalizerConfig.from_mapping(yaml.safe_load(text)) == LocalizerConfig()
    assert "laser_z_hit: 0.95" in text and "\ncorrector:\n" in text
    out = tmp_path / "loc.yaml"
    assert main(["dump-config", "--preset", "cedri_global", "--out", str(out)]) == 0
    assert LocalizerConfig.from_yaml(out) == LocalizerConfig.from_yaml(preset_path("cedri_global"))
    assert main(["dump-config", "--preset", "nope"]) == 1
    assert "unknown localizer preset 'nope'" in capsys.readouterr().err
