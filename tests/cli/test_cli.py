"""The command line: output a user reads, exit code 2 and one line on bad input."""

import subprocess
import sys

import numpy as np
import pytest

from conftest import PCL, WASHINGTON
from dbn3d import read_cloud
from dbn3d.cli import main


def test_info_on_files_reports_points_fields_colour_and_invalid(capsys):
    assert main(["info", str(PCL / "milk_cartoon_all_small_clorox.pcd"), str(PCL / "bun0.pcd")]) == 0
    out = capsys.readouterr().out
    assert "points:   241407 (65793 invalid dropped)" in out  # 307200 - 241407
    assert "DATA binary_compressed, 640x480" in out
    assert "fields:   xyz normals curvature" in out
    assert "colour:   no" in out and "colour:   yes" in out


def test_info_on_dataset_root_tabulates_categories(capsys):
    assert main(["info", str(WASHINGTON)]) == 0
    out = capsys.readouterr().out
    assert "11 views (4 of them in more than one release, each read once), 6 categories" in out
    bowl = next(line for line in out.splitlines() if line.startswith("bowl "))
    assert bowl.split() == ["bowl", "2", "3", "3", "1"]  # 2 instances; crop, full, pcd files


def test_convert_crop_set_to_pcd_and_pcd_to_ply(tmp_path, capsys):
    crop = WASHINGTON / "rgbd-dataset" / "cell_phone" / "cell_phone_1" / "cell_phone_1_1_1_depthcrop.png"
    out = tmp_path / "phone.pcd"
    assert main(["convert", str(crop), str(out), "--data", "ascii"]) == 0
    ply = tmp_path / "phone.ply"
    assert main(["convert", str(out), str(ply)]) == 0
    a, b = read_cloud(crop), read_cloud(ply)
    np.testing.assert_array_equal(a.xyz, b.xyz)
    np.testing.assert_array_equal(a.rgb, b.rgb)


@pytest.mark.parametrize("args", [["info", "missing.pcd"], ["convert", "missing.pcd", "out.pcd"],
                                  ["info", "cloud.xyz"], ["bench", "io", "--data", "."]])
def test_bad_input_prints_one_line_and_exits_2(tmp_path, monkeypatch, capsys, args):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cloud.xyz").write_text("1 2 3\n")
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dbn3d: error: ")
    assert not (tmp_path / "out.pcd").exists()


def test_convert_of_malformed_file_leaves_no_output(tmp_path, capsys):
    bad = tmp_path / "bad.pcd"
    bad.write_text("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2\n")
    assert main(["convert", str(bad), str(tmp_path / "out.pcd")]) == 2
    assert "bad.pcd" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.pcd"]


def test_console_script_help_and_version():
    out = subprocess.run([sys.executable, "-m", "dbn3d.cli", "--version"], capture_output=True, text=True)
    assert out.returncode == 0 and out.stdout.startswith("dbn3d ")
    # --version answers before the parser: none of the libraries behind its choices is imported
    probe = ("import sys; from dbn3d.cli import main; main(['--version']); "
             "print([m for m in ('torch', 'sklearn', 'scipy', 'numba') if m in sys.modules])")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    lines = out.stdout.splitlines()
    assert out.returncode == 0 and lines[0].startswith("dbn3d ") and lines[1] == "[]"
    for cmd in ("info", "convert", "demo"):
        res = subprocess.run([sys.executable, "-m", "dbn3d.cli", cmd, "--help"], capture_output=True, text=True)
        assert res.returncode == 0 and "usage: dbn3d " + cmd in res.stdout


@pytest.mark.parametrize("argv", [
    ["extract", "ROOT", "-o", "S", "--support-radius", "0"],
    ["extract", "ROOT", "-o", "S", "--support-radius", "-1"],
    ["extract", "ROOT", "-o", "S", "--support-radius", "nan"],
    ["extract", "ROOT", "-o", "S", "--normal-radius", "inf"],
    ["extract", "ROOT", "-o", "S", "--leaf", "0"],
    ["extract", "ROOT", "-o", "S", "--limit", "0"],
    ["extract", "ROOT", "-o", "S", "--limit", "-1"],
    ["extract", "ROOT", "-o", "S", "--workers", "0"],
    ["extract", "ROOT", "-o", "S", "--workers", "-5"],
    ["generate", "OUT", "--instances", "0"],
    ["train", "S", "-o", "M", "--hidden", "0"],
    ["evaluate", "S", "--protocol", "lai-instance", "-o", "R", "--max-descriptors", "0"],
    ["train", "S", "-o", "M", "--global-smoothing", "1"],
    ["evaluate", "S", "--protocol", "lai-instance", "-o", "R", "--global-smoothing", "-0.1"],
])
def test_absurd_arguments_are_refused_at_the_boundary(argv, capsys):
    """Radii must be finite and > 0, counts >= 1: exit 2 with one error line, nothing run."""
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("dbn3d ") and "error: argument" in err[-1]


def test_demo_sizes_reach_run_demo_and_exclude_each_other(monkeypatch, capsys, tmp_path):
    """``dbn3d demo`` runs the standard size, ``--quick`` and ``--full`` the others; both at once
    is a usage error."""
    import dbn3d.demo

    run_demo, asked = dbn3d.demo.run_demo, []
    monkeypatch.setattr(dbn3d.demo, "run_demo", lambda out, size, workers, seed: asked.append(size) or 0)
    out = ["--out", str(tmp_path / "demo")]
    for argv, size in ((["demo"], "standard"), (["demo", "--quick"], "quick"), (["demo", "--full"], "full")):
        assert main(argv + out) == 0 and asked[-1] == size
    with pytest.raises(SystemExit) as stop:
        main(["demo", "--quick", "--full", *out])
    assert stop.value.code == 2 and "not allowed with" in capsys.readouterr().err
    assert set(dbn3d.demo.SIZES) == {"quick", "standard", "full"}
    with pytest.raises(ValueError, match="size must be one of"):
        run_demo(tmp_path / "other", size="huge")


@pytest.mark.parametrize(("name", "content"), [("empty.txt", ""), ("header.csv", "x,y,z\n"), ("two.txt", "0.1 0.2\n0.3 0.4\n"),
                                               ("words.txt", "0.1 0.2 zero\n")])
def test_show_with_an_unreadable_keypoint_file_is_one_line_naming_it(tmp_path, capsys, name, content):
    (tmp_path / name).write_text(content)
    out = tmp_path / "picture.png"
    assert main(["show", str(PCL / "milk_color.pcd"), "-o", str(out), "--keypoints", str(tmp_path / name)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"dbn3d: error: {tmp_path / name}: ") and "Traceback" not in err
    assert not out.exists()


def test_show_writes_the_picture_its_extension_names(tmp_path, capsys):
    assert main(["show", str(PCL / "milk_color.pcd"), "-o", str(tmp_path / "k.jpg")]) == 0
    assert (tmp_path / "k.jpg").read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG, not PNG bytes under a .jpg name
    assert main(["show", str(PCL / "milk_color.pcd"), "-o", str(tmp_path / "k.bmp")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "k.bmp: pictures are written as .png, .jpg" in err[0]
    assert not (tmp_path / "k.bmp").exists()


def test_predict_names_the_argument_order_and_the_files_it_reads(tmp_path, capsys):
    from dbn3d.pretrained_model import pretrained_path

    view = WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd"
    assert main(["predict", str(view), str(pretrained_path())]) == 2
    err = capsys.readouterr().err
    assert "a model given after the files; the model comes first: dbn3d predict MODEL FILE" in err
    (tmp_path / "notes.txt").write_text("not a cloud\n")
    assert main(["predict", str(tmp_path / "notes.txt"), "--json"]) == 2
    assert "a .txt file dbn3d reads only as one of a Washington view's files" in capsys.readouterr().out


@pytest.mark.parametrize("command, wanted", [("predict", "nothing to predict: give a FILE"),
                                             ("scene", "nothing to recognise: give a FRAME")])
def test_predict_and_scene_without_an_input_say_what_to_give(capsys, command, wanted):
    assert main([command]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"dbn3d: error: {wanted}") and "[MODEL]" not in err[0], err


@pytest.mark.parametrize("command", ["extract", "train", "evaluate", "predict", "scene", "evaluate-scenes"])
def test_threads_sets_the_kernels_and_torch_before_the_command_runs(tmp_path, capsys, command):
    """``--threads N``: numba's kernels and torch on N threads (what a process beside busy ones
    needs), also for a command that then fails on its input; 0 is refused at the boundary."""
    import numba
    import torch

    missing, out = "/nonexistent/input", str(tmp_path / "out")
    argv = {"extract": [missing, "-o", out], "train": [missing, "-o", out],
            "evaluate": [missing, "--protocol", "lai-instance", "-o", out], "predict": [missing],
            "scene": [missing], "evaluate-scenes": ["pretrained", missing, "-o", out]}[command]
    before = numba.get_num_threads(), torch.get_num_threads()
    try:
        assert main([command, *argv, "--threads", "1"]) == 2
        assert (numba.get_num_threads(), torch.get_num_threads()) == (1, 1)
    finally:
        numba.set_num_threads(before[0])
        torch.set_num_threads(before[1])
    assert missing in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main([command, *argv, "--threads", "0"])
    assert stop.value.code == 2 and "--threads: must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.parametrize("n", [0, -1, 1.5, True, "2"])
def test_set_threads_refuses_what_is_no_thread_count(n):
    import dbn3d

    with pytest.raises(ValueError, match="set_threads: n must be an integer >= 1"):
        dbn3d.set_threads(n)


def test_a_file_predict_cannot_read_is_named_once(tmp_path, capsys):
    """The reason is one stderr line; the table row says only that this file failed."""
    missing = tmp_path / "nofile.pcd"
    assert main(["predict", str(missing), str(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")]) == 2
    captured = capsys.readouterr()
    both = captured.out + captured.err
    assert both.count("No such file or directory") == 1, both
    assert f"dbn3d: error: {missing}: cannot read file: No such file or directory" in captured.err
    rows = {line.split()[0]: line.split()[1] for line in captured.out.splitlines()[1:]}
    assert rows["nofile.pcd"] == "error" and rows["bowl_2_1_1.pcd"] == "bowl"


def test_a_library_warning_during_predict_is_shown_once(monkeypatch, capsys):
    """Another library's warning while a file is predicted (numba's threading layer beside Open3D's
    TBB, a scikit-learn convergence warning) was replayed inside the recording of warnings, which
    recorded it again: predict never ended and filled the memory."""
    import warnings

    from dbn3d.pipeline import Recognizer

    describe = Recognizer.describe

    def warning_describe(self, cloud):
        warnings.warn("a library's own warning", UserWarning, stacklevel=1)
        return describe(self, cloud)

    monkeypatch.setattr(Recognizer, "describe", warning_describe)
    with pytest.warns(UserWarning, match="a library's own warning") as shown:
        assert main(["predict", str(WASHINGTON / "rgbd-dataset_pcd_ascii" / "bowl_2_1_1.pcd")]) == 0
    assert sum("a library's own warning" in str(w.message) for w in shown) == 1
    assert "bowl_2_1_1.pcd" in capsys.readouterr().out  # and the file was predicted
