"""Parsers: engine dumps -> run folders; truncated, corrupt or foreign dumps are reported
with the file and line (never parsed into nonsense); the runner's and CLI's errors."""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from refharness import CASES, run_engine
from reference import cli
from reference.dumps import DumpError
from reference.errors import ReferenceError


@pytest.fixture(scope="module")
def decks(tmp_path_factory, engines_installed):
    out = {}
    for engine in ("liggghts", "yade"):
        deck, run = run_engine(CASES / "impact_pair.toml", engine, tmp_path_factory.mktemp(engine))
        out[engine] = (deck, run)
    return out


def _parse(engine, deck, run):
    if engine == "liggghts":
        from reference.liggghts.parse import parse
    else:
        from reference.yade.parse import parse
    return parse(deck, run)


def _copy(deck, tmp_path):
    target = tmp_path / "deck"
    shutil.copytree(deck, target)
    return target


def _dump(engine, deck):
    return deck / ("dumps/particles.dump" if engine == "liggghts" else "dumps/frames.txt")


@pytest.mark.parametrize("engine", ["liggghts", "yade"])
def test_parsed_run_folder_has_the_layout(decks, engine):
    from lsdem.write.trajectory import read_trajectory

    deck, run = decks[engine]
    for name in ("case.toml", "provenance.json", "thermo.csv", "trajectory.h5"):
        assert (run / name).is_file(), name
    data = read_trajectory(run / "trajectory.h5")
    assert data["attrs"]["engine"] == engine
    assert data["frames/position"].shape == (601, 2, 3)
    assert np.allclose(data["frames/quaternion"][:, :, 0], 1.0)  # spheres: identity
    assert list(data["particles/species"]) == [0, 1]  # x < 0 blue at the start
    assert data["frames/time"][1] == pytest.approx(1e-6)
    # the contact of the impact: normal force on particle 0 points along -x (pushes it back)
    offsets = data["contacts/frame_offset"]
    k = int(np.flatnonzero(np.diff(offsets))[len(np.flatnonzero(np.diff(offsets))) // 2])
    i = data["contacts/i"][offsets[k]]
    normal = data["contacts/normal"][offsets[k]]
    assert normal[0] * (1 if i == 1 else -1) > 0.99
    assert data["contacts/normal_force"][offsets[k]] > 0
    # the same start as lsdem: the deck's packing
    assert np.allclose(data["frames/position"][0], [[-0.00201, 0, 0], [0.00201, 0, 0]], atol=1e-12)


@pytest.mark.parametrize("engine", ["liggghts", "yade"])
def test_a_dump_cut_mid_frame_is_reported_with_file_and_line(decks, engine, tmp_path):
    deck = _copy(decks[engine][0], tmp_path)
    path = _dump(engine, deck)
    lines = path.read_text().splitlines(keepends=True)
    cut = len(lines) // 2
    while lines[cut].startswith(("ITEM", "FRAME", "END")):
        cut += 1
    path.write_text("".join(lines[:cut]) + lines[cut][: len(lines[cut]) // 2])  # half a row, then the end
    with pytest.raises(DumpError) as info:
        _parse(engine, deck, tmp_path / "run")
    message = str(info.value)
    assert str(path) in message and ("truncated" in message or "values, expected" in message), message
    assert f":{cut + 1}:" in message or "truncated" in message
    assert not (tmp_path / "run" / "trajectory.h5").exists()
    assert not (tmp_path / "run" / ".trajectory.h5.partial").exists()


@pytest.mark.parametrize("engine", ["liggghts", "yade"])
def test_a_corrupt_number_is_reported_with_its_line(decks, engine, tmp_path):
    deck = _copy(decks[engine][0], tmp_path)
    path = _dump(engine, deck)
    lines = path.read_text().splitlines(keepends=True)
    row = next(k for k in range(len(lines) // 3, len(lines)) if lines[k].startswith(("1 ", "P 1 ")))
    fields = lines[row].split()
    fields[3] = "1.2.3e-4"
    lines[row] = " ".join(fields) + "\n"
    path.write_text("".join(lines))
    with pytest.raises(DumpError, match=rf"{path.name}:{row + 1}: .*'1\.2\.3e-4', not a number"):
        _parse(engine, deck, tmp_path / "run")


def test_a_wrong_column_header_is_reported(decks, tmp_path):
    deck = _copy(decks["liggghts"][0], tmp_path)
    path = _dump("liggghts", deck)
    text = path.read_text()
    header = next(k for k, line in enumerate(text.splitlines()) if line.startswith("ITEM: ATOMS"))
    path.write_text(text.replace("omegax omegay omegaz", "fx fy fz", 1))
    with pytest.raises(DumpError, match=rf"particles.dump:{header + 1}: wrong column header"):
        _parse("liggghts", deck, tmp_path / "run")


def test_a_foreign_yade_file_is_refused(decks, tmp_path):
    deck = _copy(decks["yade"][0], tmp_path)
    path = _dump("yade", deck)
    path.write_text("x y z\n1 2 3\n")
    with pytest.raises(DumpError, match=r"frames.txt:1: not a YADE frame file"):
        _parse("yade", deck, tmp_path / "run")


def test_a_contact_dump_missing_frames_is_reported(decks, tmp_path):
    deck = _copy(decks["liggghts"][0], tmp_path)
    path = deck / "dumps/contacts.dump"
    lines = path.read_text().splitlines(keepends=True)
    cut = next(k for k in range(len(lines) // 2, len(lines)) if lines[k].startswith("ITEM: TIMESTEP"))
    path.write_text("".join(lines[:cut]))  # whole frames, the rest gone
    with pytest.raises(DumpError, match=r"contacts.dump.*no frame for timestep"):
        _parse("liggghts", deck, tmp_path / "run")


def test_a_missing_engine_names_the_install_command(tmp_path, monkeypatch):
    from reference.engines import run_deck, write_deck

    deck = tmp_path / "deck"
    write_deck(CASES / "impact_pair.toml", "liggghts", "sphere", deck)
    monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
    with pytest.raises(ReferenceError, match=r"liggghts: not found on PATH; .*apt-get install -y liggghts yade"):
        run_deck(deck, quiet=True)


def test_cli_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert cli.main(["run", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no such deck folder" in err
    assert cli.main(["deck", str(CASES / "impact_pair.toml"), "--engine", "liggghts", "--model", "levelset",
                     "--out", str(tmp_path / "d")]) == 2
    assert "LIGGGHTS has no level-set bodies" in capsys.readouterr().err
    assert cli.main(["deck", str(CASES / "impact_pair.toml"), "--engine", "yade", "--out", str(tmp_path / "d2"),
                     "--set", "material.poisson_ratio=0.7"]) == 2
    assert "poisson_ratio" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        cli.main(["deck", "x.toml", "--engine", "abaqus", "--out", "d"])
    assert info.value.code == 2


def test_register_adds_the_reference_command_to_a_parser():
    from shtools.cli import OneLineParser

    parser = OneLineParser(prog="lsdem")
    sub = parser.add_subparsers(dest="command", parser_class=OneLineParser)
    cli.register(sub)
    args = parser.parse_args(["reference", "run", "DIR", "--threads", "2"])
    assert args.handler is cli.cmd_run and args.threads == 2 and args.dir == "DIR"
    args = parser.parse_args(["reference", "compare", "A", "B", "--out", "C"])
    assert args.handler is cli.cmd_compare and args.runs == ["A", "B"]
