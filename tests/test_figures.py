"""`flexarm figures`: valid PNGs of plausible size with content, and clear errors."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import flexarm_core as fc
from app.cli import main
from app.figures import FIGURES, UNITS, gains_text

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the PNG header; fails unless the file starts like a PNG."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def figure_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("figures") / "new" / "dir"  # created by the command
    main(["figures", "--preset", "paper", "-o", str(out)])
    return out


def test_every_figure_is_a_png_of_plausible_size(figure_dir: Path) -> None:
    assert sorted(p.name for p in figure_dir.iterdir()) == sorted(f"{n}.png" for n in FIGURES)
    for name in FIGURES:
        path = figure_dir / f"{name}.png"
        width, height = png_size(path)
        assert 400 <= width <= 2000 and 200 <= height <= 1500, (name, width, height)
        assert 10_000 < path.stat().st_size < 500_000, name
        with Image.open(path) as image:
            assert image.size == (width, height)
            pixels = np.asarray(image.convert("L"))
        assert (pixels < 128).mean() > 0.005, f"{name} looks blank"


def test_figures_differ_between_presets(figure_dir: Path, tmp_path: Path) -> None:
    main(["figures", "--preset", "de-luca-siciliano-1991", "-o", str(tmp_path)])
    for name in FIGURES:
        assert (tmp_path / f"{name}.png").read_bytes() != (figure_dir / f"{name}.png").read_bytes()


def test_paper_units_give_the_papers_numbers() -> None:
    # The paper quotes g11 = g21 = 800 oz-in/rad, g12 = 1500, g22 = 200 oz-in/(rad/s) and
    # eta_ddot_max = (180, 21) oz-in; the paper preset holds them in SI units.
    text = gains_text(fc.load_preset("paper"), UNITS["paper"])
    assert "g11 = 800, g21 = 800 oz-in/rad" in text
    assert "g12 = 1500, g22 = 200 oz-in/(rad/s)" in text
    assert "η̈max = (180, 21) oz-in" in text
    assert UNITS["paper"].of("rad")[1] * np.pi == pytest.approx(180.0)


def test_paper_units_draw_other_figures(figure_dir: Path, tmp_path: Path) -> None:
    main(["figures", "--preset", "paper", "--units", "paper", "-o", str(tmp_path)])
    for name in FIGURES:  # other axes, and the gains in oz-in in every subtitle
        assert (tmp_path / f"{name}.png").read_bytes() != (figure_dir / f"{name}.png").read_bytes()


def run_failing(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run the CLI expecting exit status 2; returns its stderr."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


def test_unknown_preset_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = run_failing(["figures", "--preset", "nope", "-o", str(tmp_path)], capsys)
    assert "preset" in err and "nope" in err and "paper" in err


def test_bad_config_value_names_the_field(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[maneuver]\neta_ddot_max = [1.0, -2.0]\n")
    err = run_failing(["figures", "--config", str(bad), "-o", str(tmp_path / "out")], capsys)
    assert "maneuver.eta_ddot_max[1]" in err
    assert not (tmp_path / "out").exists()


def test_preset_and_config_are_exclusive(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    err = run_failing(["figures", "-o", str(tmp_path)], capsys)
    assert "--preset" in err and "--config" in err


def test_output_that_is_a_file_is_refused(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    taken = tmp_path / "taken"
    taken.write_text("not a directory")
    err = run_failing(["figures", "--preset", "paper", "-o", str(taken)], capsys)
    assert "--output" in err and str(taken) in err
