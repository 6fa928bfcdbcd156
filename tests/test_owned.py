"""One ownership rule for every path sphjax writes (``sphjax.running.owned``, ``rundir.claim``).

A single file or side file is sphjax's when it carries the mark (a JSON key, a PNG text
chunk, a GIF comment): one without it is refused with what to do, one with it replaced
only with ``--overwrite``. A manifest is data, not authority: one that does not parse,
has fields of the wrong types or lists a path not strictly inside its directory is
refused before anything is deleted.
"""

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pytest  # noqa: E402

from sphjax import cli, scenes  # noqa: E402
from sphjax.running import owned, rundir
from sphjax.scene import SceneError  # noqa: E402

SCENE = scenes.poiseuille(10)
USER = b"a user's file\n"


def _refusal(capsys, argv) -> str:
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


def test_marks_travel_inside_json_png_and_gif(tmp_path):
    owned.write_json(tmp_path / "a.json", {"x": 1})
    assert json.loads((tmp_path / "a.json").read_text())["sphjax"] == rundir.version()
    fig = plt.figure()
    owned.save_figure(fig, tmp_path / "a.png")
    plt.close(fig)
    from PIL import Image

    Image.new("RGB", (4, 4)).save(tmp_path / "b.gif", comment=owned.comment().encode())
    Image.new("RGB", (4, 4)).save(tmp_path / "c.gif")
    (tmp_path / "d.json").write_text('{"x": 1}')
    (tmp_path / "e.png").write_bytes(b"\x89PNG not really")
    found = {p.name: owned.marked(p) for p in sorted(tmp_path.iterdir())}
    assert found == {
        "a.json": True,
        "a.png": True,
        "b.gif": True,
        "c.gif": False,
        "d.json": False,
        "e.png": False,
    }


@pytest.mark.parametrize(
    "argv, side",
    [
        (["validate", "poiseuille", "--json", "{d}/v.json"], "{d}/v.png"),
        (["ensemble", "{d}", "--out", "{d}/e.json"], "{d}/e.png"),
        (["fit", "--targets", "{d}/t.json", "--out", "{d}/f.json"], "{d}/f.history.json"),
    ],
    ids=["validate figure", "ensemble figure", "fit history"],
)
def test_a_side_file_sphjax_did_not_write_is_refused_and_kept(tmp_path, capsys, argv, side):
    (tmp_path / "observables.json").write_text("[]")  # ensemble's run: read after the check
    targets = {
        "series": [{"re": 0.01, "times": [1e-3], "heights": [1e-6]}],
        "fit": {"K_ad": 9e9},
        "scene": {"dx": 2e-6},
    }
    (tmp_path / "t.json").write_text(json.dumps(targets))
    side = Path(side.format(d=tmp_path))
    side.write_bytes(USER)
    message = _refusal(capsys, [*(a.format(d=tmp_path) for a in argv), "--overwrite"])
    assert str(side) in message and "not written by sphjax" in message
    assert side.read_bytes() == USER


def test_a_file_sphjax_wrote_is_replaced_only_with_overwrite(tmp_path):
    path = tmp_path / "v.json"
    owned.write_json(path, {"x": 1})
    with pytest.raises(SceneError, match="--overwrite"):
        owned.check(path, "--json", overwrite=False)
    assert owned.check(path, "--json", overwrite=True) == path
    path.write_text('{"x": 2}')  # edited by hand without the mark: no longer sphjax's
    with pytest.raises(SceneError, match="not written by sphjax"):
        owned.check(path, "--json", overwrite=True)


def _claimed(directory: Path, files) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    record = {"sphjax": rundir.version(), "kind": "run", "scene": "x", "files": files}
    (directory / rundir.MANIFEST).write_text(json.dumps(record))
    return directory


@pytest.mark.parametrize(
    "files",
    [["../outside.txt"], ["."], [""], ["/etc/passwd"], ["a/../../outside.txt"], [5], "x"],
    ids=["parent", "dot", "empty", "absolute", "climbing", "not a string", "not a list"],
)
def test_a_manifest_naming_paths_outside_is_refused_and_nothing_deleted(tmp_path, files):
    outside = tmp_path / "outside.txt"
    outside.write_bytes(USER)
    run = _claimed(tmp_path / "run", files)
    (run / "mine.txt").write_bytes(USER)
    with pytest.raises(SceneError, match="not a sphjax manifest sphjax can follow"):
        rundir.claim(run, SCENE, "run", overwrite=True)
    assert outside.read_bytes() == USER and (run / "mine.txt").read_bytes() == USER


def test_a_link_out_of_the_directory_is_not_followed(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_bytes(USER)
    run = _claimed(tmp_path / "run", ["link.txt"])
    (run / "link.txt").symlink_to(outside)
    (run / "loop").symlink_to(run)
    for listed in (["link.txt"], ["loop"]):
        _claimed(run, listed)
        with pytest.raises(SceneError, match="strictly inside"):
            rundir.clear_run(run)
    assert outside.read_bytes() == USER


@pytest.mark.parametrize("text", ['{"sphjax": "0.1", "kind": "run", "files": [', "[]", "null"])
def test_a_manifest_that_does_not_parse_or_is_no_object_is_refused(tmp_path, capsys, text):
    run = tmp_path / "run"
    run.mkdir()
    (run / rundir.MANIFEST).write_text(text)
    message = _refusal(capsys, ["run", "poiseuille", "--out", str(run), "--overwrite", "--check"])
    assert rundir.MANIFEST in message and "move the directory away" in message
    assert (run / rundir.MANIFEST).read_text() == text


def test_a_bad_member_manifest_stops_a_sweep_before_anything_is_deleted(tmp_path):
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    record = {"sphjax": rundir.version(), "kind": "sweep", "scene": "x"}
    (sweep / rundir.MANIFEST).write_text(json.dumps({**record, "files": ["a.json", "member_000"]}))
    owned.write_json(sweep / "a.json", {})
    _claimed(sweep / "member_000", ["../../outside.txt"])
    with pytest.raises(SceneError, match="strictly inside"):
        rundir.clear_run(sweep)
    assert (sweep / "a.json").exists()


def test_a_file_in_a_run_directory_that_its_manifest_does_not_list_is_not_taken(tmp_path):
    run = _claimed(tmp_path / "run", [])
    (run / "observables.json").write_bytes(USER)
    with pytest.raises(SceneError, match="did not write it"):
        rundir.own(run, run / "observables.json")
    assert (run / "observables.json").read_bytes() == USER
