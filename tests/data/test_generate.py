"""The dataset generator: schema, manifest, determinism, resume after kill -9 and bad input."""

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from graphmatic_pl.cli import main
from graphmatic_pl.data import generate
from graphmatic_pl.data.distinct import circular_linf
from graphmatic_pl.data.generate import GenerationSpec, generate_dataset, plan_configurations
from graphmatic_pl.data.storage import columns, read_manifest, sha256_file
from graphmatic_pl.kinematics import dh_chain, load_family, pose_from_matrix

SMALL = dict(samples_per_config=1500, configs=3, validation_samples=400, validation_configs=2, seed=3)


def digests(folder: Path) -> dict[str, str]:
    return {p.name: sha256_file(p) for p in sorted(folder.iterdir()) if not p.name.startswith(".")}


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    return generate_dataset(GenerationSpec(load_family("dof3"), **SMALL), root, progress=False)


def test_files_schema_and_manifest(small_dataset):
    manifest = read_manifest(small_dataset, verify=True)
    names = sorted(p.name for p in small_dataset.iterdir() if not p.name.startswith("."))
    assert names == ["config_00.parquet", "config_01.parquet", "config_02.parquet", "manifest.json",
                     "validation.parquet"]
    roles = [c["role"] for c in manifest["configurations"]]
    assert roles.count("extrapolation") == 1 and roles.count("train") == 2 and roles.count("validation") == 2
    assert manifest["family"]["name"] == "dof3" and len(manifest["family"]["joints"]) == 3
    assert manifest["seed"] == 3 and manifest["link_radius"] == pytest.approx(0.02)
    assert set(manifest["files"]) == {n for n in names if n.endswith(".parquet")}
    for conf in manifest["configurations"]:
        c = conf["counts"]
        assert c["accepted"] == conf["samples"]
        assert set(c) == {"accepted", "rejected_ground", "rejected_self_collision", "rejected_duplicate"}
    assert manifest["counts"]["accepted"] == 3 * 1500 + 400

    df = pd.read_parquet(small_dataset / "config_00.parquet")
    assert list(df.columns) == columns(3)
    assert list(df.columns[:7]) == ["config_id", "theta_1", "theta_deg_1", "a_1", "d_1", "alpha_1", "theta_off_1"]
    assert list(df.columns[-10:]) == ["x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy", "qz"]
    assert len(df) == 1500 and (df.config_id == 0).all()
    theta = df[[f"theta_{i}" for i in (1, 2, 3)]].to_numpy()
    assert theta.min() >= 0 and theta.max() < 2 * math.pi
    np.testing.assert_allclose(df[[f"theta_deg_{i}" for i in (1, 2, 3)]].to_numpy(), np.degrees(theta))
    val = pd.read_parquet(small_dataset / "validation.parquet")
    assert len(val) == 400 and sorted(val.config_id.unique()) == [3, 4]


def test_roles_and_link_lengths(small_dataset):
    manifest = read_manifest(small_dataset)
    confs = manifest["configurations"]
    main_confs = [c for c in confs if c["role"] != "validation"]
    extrap = max(main_confs, key=lambda c: sum(c["link_lengths"]))
    assert extrap["role"] == "extrapolation"
    train = np.array([c["link_lengths"] for c in main_confs if c["role"] == "train"])
    for c in confs:
        if c["role"] == "validation":
            u = np.array(c["link_lengths"])
            assert np.all(u >= train.min(0)) and np.all(u <= train.max(0))
            assert u.sum() <= train.sum(1).max()
        df = pd.read_parquet(small_dataset / c["file"]).query(f"config_id == {c['config_id']}")
        np.testing.assert_allclose(df.d_1, c["link_lengths"][0])
        np.testing.assert_allclose(df.a_2, c["link_lengths"][1])
        np.testing.assert_allclose(df.a_3, c["link_lengths"][2])


def test_stored_pose_is_forward_kinematics(small_dataset):
    fam = load_family("dof3")
    manifest = read_manifest(small_dataset)
    conf = manifest["configurations"][1]
    df = pd.read_parquet(small_dataset / conf["file"]).iloc[:200]
    chain = dh_chain(fam.dh_table(np.array(conf["link_lengths"])))
    theta = torch.tensor(df[["theta_1", "theta_2", "theta_3"]].to_numpy())
    pose = pose_from_matrix(chain.forward_kinematics(theta).get_matrix()).numpy()
    np.testing.assert_allclose(df[["x", "y", "z", "roll", "pitch", "yaw", "qw", "qx", "qy", "qz"]].to_numpy(),
                               pose, atol=1e-12)


def test_samples_are_distinct_and_collision_free(small_dataset):
    from graphmatic_pl.data.collision import FREE, LinkGeometry, make_checker

    fam = load_family("dof3")
    conf = read_manifest(small_dataset)["configurations"][0]
    df = pd.read_parquet(small_dataset / conf["file"])
    deg = df[["theta_deg_1", "theta_deg_2", "theta_deg_3"]].to_numpy()
    period = np.full(3, 360.0)
    nearest = min(circular_linf(deg[i], deg[i + 1 :], period).min() for i in range(len(deg) - 1))
    assert nearest > 1.0
    geometry = LinkGeometry.from_table(fam.dh_table(np.array(conf["link_lengths"])), fam.link_radius)
    outcome = make_checker(geometry, "fcl").check(np.radians(deg[:300]))
    assert (outcome == FREE).all()


@pytest.mark.slow
def test_same_arguments_same_bytes_whatever_workers(tmp_path, small_dataset):
    spec = GenerationSpec(load_family("dof3"), **SMALL)
    again = generate_dataset(spec, tmp_path / "two", workers=2, progress=False)
    assert again.name == small_dataset.name
    assert digests(again) == digests(small_dataset)


def test_different_arguments_never_share_a_folder():
    fam = load_family("dof3")
    names = {GenerationSpec(fam, **{**SMALL, **change}).folder_name() for change in
             [{}, {"seed": 4}, {"samples_per_config": 1501}, {"configs": 4}, {"validation_samples": 401},
              {"validation_configs": 3}, {"collision": "fcl"}]}
    assert len(names) == 7
    assert GenerationSpec(load_family("dof5"), **SMALL).folder_name() not in names
    for sampling in ("clipped", "uniform"):
        assert GenerationSpec(fam.with_length_sampling(sampling), **SMALL).folder_name() not in names


# Folder names computed by earlier releases for seed 0 and the default counts, by family, reading and
# samples per configuration. The first release had no length_rule.sampling (its only reading was
# `clipped`); none of them had the validation chain condition.
EARLIER_FOLDERS = {
    ("dof3", "clipped", 20_000): "dof3_n20000_c10_val10000_s0_88c627fd53",  # the first release
    ("dof5", "rule", 100_000): "dof5_n100000_c10_val10000_s0_1448bca300",
    ("dof6", "rule", 100_000): "dof6_n100000_c10_val10000_s0_ae417c2eed",
    ("dof3", "rule", 500_000): "dof3_n500000_c10_val10000_s0_c75ceaad17",
    ("dof3", "rule", 20_000): "dof3_n20000_c10_val10000_s0_b17d84e886",
}


def _spec(name: str, sampling: str, samples: int) -> GenerationSpec:
    return GenerationSpec(load_family(name).with_length_sampling(sampling), samples_per_config=samples)


def test_datasets_of_earlier_releases_keep_their_folders_where_their_validation_set_is_unchanged():
    # Datasets generated then are found, not regenerated, where the chain condition leaves the
    # validation configurations as they were.
    for key in [("dof3", "clipped", 20_000), ("dof5", "rule", 100_000), ("dof6", "rule", 100_000)]:
        spec = _spec(*key)
        assert spec.folder_name() == EARLIER_FOLDERS[key]
        assert generate._plan(spec, chain_limit=False) == plan_configurations(spec)
    assert load_family("dof6").with_length_sampling("clipped").digest() == "9cf0573f"


@pytest.mark.parametrize("samples", [500_000, 20_000])
def test_datasets_whose_validation_set_changed_get_new_folders(samples):
    # dof3 at seed 0 (the paper's size and the quickstart's): the first rule's validation configuration
    # 15 is a 134.9 cm chain, longer than every training chain (133.2 cm); the chain condition replaces it
    # and, drawing on from another point of the stream, the four after it.
    spec = _spec("dof3", "rule", samples)
    first, now = generate._plan(spec, chain_limit=False), plan_configurations(spec)
    assert first[:15] == now[:15] and all(a != b for a, b in zip(first[15:], now[15:]))
    train = max(sum(p.lengths) for p in now if p.role == "train")
    assert train == pytest.approx(1.3316, abs=1e-4) and sum(first[15].lengths) == pytest.approx(1.349, abs=1e-3)
    old = EARLIER_FOLDERS[("dof3", "rule", samples)]
    assert spec.folder_name() != old and spec.folder_name()[:-10] == old[:-10]
    assert spec.content()["validation_rule"] == "links_and_chain"


@pytest.mark.parametrize("sampling", ["rule", "clipped", "uniform"])
@pytest.mark.parametrize("name", ["dof3", "dof5", "dof6"])
def test_validation_configurations_lie_within_reach_of_the_training_ones(name, sampling):
    # The paper's validation link lengths lie "within the reachable area of the training datasets":
    # every link inside the training min-max is not enough, the chain (sum of U_i) must not be longer
    # than the longest training chain either. The first rule broke it in 3.5-55 % of these seeds.
    fam = load_family(name).with_length_sampling(sampling)
    for seed in range(200):
        plans = plan_configurations(GenerationSpec(fam, 10, seed=seed))
        train = np.array([p.lengths for p in plans if p.role == "train"])
        val = np.array([p.lengths for p in plans if p.role == "validation"])
        assert len(train) == 9 and len(val) == 10
        assert np.all(val >= train.min(0)) and np.all(val <= train.max(0)), seed
        assert val.sum(1).max() <= train.sum(1).max(), seed


def test_no_validation_configuration_within_reach(tmp_path, capsys, monkeypatch):
    # Two configurations: one extrapolates, one trains, so the training min-max is a single point that
    # no draw hits. (Fewer tries than the default keep the test fast; the message is the same.)
    monkeypatch.setattr(generate, "_LINK_TRIES", 1000)
    root = tmp_path / "root"
    err = expect_error(capsys, ["--family", "dof3", "--root", str(root), "--samples-per-config", "10",
                                "--configs", "2", "--validation-configs", "1", "--quiet"],
                       "no validation configuration with every link length within the training ranges")
    assert "longest training chain after 1000 draws; use more --configs" in err
    assert not root.exists()


def test_generate_takes_a_reading_of_the_length_rule(tmp_path, capsys):
    args = ["generate", "--family", "dof3", "--root", str(tmp_path), "--samples-per-config", "20", "--configs", "3",
            "--validation-samples", "0", "--quiet"]
    with pytest.raises(SystemExit) as info:
        main([*args, "--length-sampling", "uniform"])
    assert info.value.code == 0
    manifest = read_manifest(Path(capsys.readouterr().out.strip()))
    assert manifest["family"]["length_rule"]["sampling"] == "uniform"
    for conf in manifest["configurations"]:
        u = conf["link_lengths"]
        assert 0.24 <= u[1] <= 0.36 and 0.15 <= u[2] <= 0.20
    with pytest.raises(SystemExit) as info:
        main([*args, "--length-sampling", "table"])
    assert info.value.code == 2


def test_plan_is_seeded():
    fam = load_family("dof6")
    one = plan_configurations(GenerationSpec(fam, 10, seed=1))
    assert one == plan_configurations(GenerationSpec(fam, 10, seed=1))
    assert one != plan_configurations(GenerationSpec(fam, 10, seed=2))
    assert len([p for p in one if p.role == "validation"]) == 10
    assert sum(p.samples for p in one if p.role == "validation") == 10_000


def test_rerun_is_a_no_op_and_damage_is_repaired(tmp_path):
    spec = GenerationSpec(load_family("dof3"), samples_per_config=300, configs=3, validation_samples=50,
                          validation_configs=1)
    folder = generate_dataset(spec, tmp_path, progress=False)
    before = digests(folder)
    mtime = (folder / "config_00.parquet").stat().st_mtime_ns
    assert generate_dataset(spec, tmp_path, progress=False) == folder
    assert (folder / "config_00.parquet").stat().st_mtime_ns == mtime
    (folder / "config_01.parquet").write_bytes(b"corrupted")
    generate_dataset(spec, tmp_path, progress=False)
    assert digests(folder) == before


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "graphmatic_pl", "generate", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_resume_after_kill_9(tmp_path):
    args = ["--family", "dof3", "--samples-per-config", "60000", "--configs", "6", "--validation-samples", "500",
            "--validation-configs", "1", "--seed", "1", "--quiet"]
    reference = run_cli(*args, "--root", str(tmp_path / "ref"))
    assert reference.returncode == 0, reference.stderr
    ref_folder = Path(reference.stdout.strip().splitlines()[-1])

    root = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "graphmatic_pl", "generate", *args, "--root", str(root)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list(root.glob("*/config_01.parquet")):
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    folder = root / ref_folder.name
    assert not (folder / "manifest.json").exists(), "killed too late to test resuming"
    finished = [p.name for p in folder.glob("config_*.parquet")]
    for name in finished:  # a file with its final name is always complete
        pd.read_parquet(folder / name)
    resumed = run_cli(*args, "--root", str(root), "--workers", "2")  # another worker count, same files
    assert resumed.returncode == 0, resumed.stderr
    assert digests(folder) == digests(ref_folder)
    assert not list(folder.glob(".*.tmp-*"))


def expect_error(capsys, args, fragment):
    with pytest.raises(SystemExit) as info:
        main(["generate", *args])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err and fragment in err
    return err


def test_bad_inputs(tmp_path, capsys):
    root = tmp_path / "root"
    base = ["--root", str(root), "--samples-per-config", "10", "--quiet"]
    expect_error(capsys, ["--family", "dof7", *base], "unknown family 'dof7'")
    bad = tmp_path / "bad.yaml"
    bad.write_text("joints: [1, 2\n")
    expect_error(capsys, ["--family", str(bad), *base], "not valid YAML")
    bad.write_text("joints:\n  - {theta: [0, 6.28], theta_off: 0, a: [0.2, 0.1], d: 0, alpha: 0, length: a}\n")
    expect_error(capsys, ["--family", str(bad), *base], "min <= max")
    bad.write_text("joints:\n  - {theta: [0, 6.28], theta_off: 0, a: 0, d: -0.3, alpha: 0, length: d}\n")
    expect_error(capsys, ["--family", str(bad), *base], "link length > 0")
    bad.write_text("joints:\n  - {theta: [0, 6.28], theta_off: 0, a: 0, d: 0, alpha: 0, length: d}\n")
    expect_error(capsys, ["--family", str(bad), *base], "link length > 0")
    expect_error(capsys, ["--family", "dof3", "--root", str(root), "--samples-per-config", "50000000"],
                 "cannot hold more than 46655999 samples")
    expect_error(capsys, ["--family", "dof3", "--root", str(root), "--samples-per-config", "0"],
                 "samples per configuration 0")
    expect_error(capsys, ["--family", "dof3", *base, "--configs", "1"], "configurations 1: expected >= 2")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00joints")
    expect_error(capsys, ["--family", str(binary), *base], "is not a readable text file")
    expect_error(capsys, ["--family", "dof3", *base, "--collision", "bullet"], "invalid choice: 'bullet'")
    expect_error(capsys, ["--family", "dof3", *base, "--samples-per-config", "many"], "invalid int value")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    expect_error(capsys, ["--family", "dof3", "--root", str(blocker / "sub"), "--samples-per-config", "10"],
                 "is not writable")
    assert not root.exists()


def test_impossible_counts_for_a_small_joint_space(tmp_path, capsys):
    # Two joints of 3 degrees: the volume bound allows 15 samples more than 1 degree apart; in fact only
    # 3 x 3 = 9 fit, which the generator finds out while sampling (the stall rule).
    fam = tmp_path / "tiny.yaml"
    fam.write_text("units: {length: m, angle: deg}\njoints:\n"
                   "  - {theta: [0, 3], theta_off: 0, a: 0, d: 0.5, alpha: 90, length: d}\n"
                   "  - {theta: [0, 3], theta_off: 0, a: 0.3, d: 0, alpha: 0, length: a}\n")
    common = ["--family", str(fam), "--root", str(tmp_path / "r"), "--validation-samples", "0", "--quiet"]
    expect_error(capsys, [*common, "--samples-per-config", "16"], "cannot hold more than 15 samples")
    assert not (tmp_path / "r").exists()
    expect_error(capsys, [*common, "--samples-per-config", "10"], "cannot hold 10 collision-free samples")
    assert not list((tmp_path / "r").iterdir())


@pytest.mark.slow
def test_cli_prints_summary(tmp_path):
    out = run_cli("--family", "dof5", "--root", str(tmp_path), "--samples-per-config", "200", "--configs", "3",
                  "--validation-samples", "20", "--validation-configs", "1")
    assert out.returncode == 0, out.stderr
    assert "accepted 620 of" in out.stdout and "extrapolation" in out.stdout
    manifest = json.loads(next(tmp_path.glob("*/manifest.json")).read_text())
    assert manifest["family"]["name"] == "dof5"
