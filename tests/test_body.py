"""Bodies: gene counts, ranges, the hand-designed defaults, and bodies that change with genes."""

from __future__ import annotations

import math
import os

import numpy as np
import pybullet as pb
import pybullet_data
import pytest

from coevolve.body.mjcf import fmt
from coevolve.robots import make_body
from coevolve.robots import robot as registered

ROBOTS = ("walker", "cheetah", "chain7", "chain13")  # the paper's robots
GENE_COUNTS = {"walker": 14, "cheetah": 34, "chain7": 32, "chain13": 62}


@pytest.fixture
def client():
    c = pb.connect(pb.DIRECT)
    yield c
    pb.disconnect(c)


def load(c: int, xml: str, tmp_path, name: str = "body.xml") -> int:
    path = tmp_path / name
    path.write_text(xml)
    pb.resetSimulation(physicsClientId=c)
    pb.setPhysicsEngineParameter(enableFileCaching=0, physicsClientId=c)
    return pb.loadMJCF(str(path), physicsClientId=c)[0]


def links(c: int, uid: int) -> dict[str, dict]:
    """Per link name: joint name, limits, mass, COM and joint pivot in world coordinates."""
    out = {}
    for j in range(pb.getNumJoints(uid, physicsClientId=c)):
        info = pb.getJointInfo(uid, j, physicsClientId=c)
        state = pb.getLinkState(uid, j, computeForwardKinematics=1, physicsClientId=c)
        out[info[12].decode()] = {
            "joint": info[1].decode(), "type": info[2], "limits": (info[8], info[9]),
            "mass": pb.getDynamicsInfo(uid, j, physicsClientId=c)[0], "com": state[0],
        }
    return out


@pytest.mark.parametrize("robot", ROBOTS)
def test_gene_counts_names_and_ranges(robot):
    body = make_body(robot)
    assert body.n_genes == GENE_COUNTS[robot]
    assert len(set(body.gene_names)) == body.n_genes
    for name, (lo, hi) in body.ranges.items():
        assert lo <= body.defaults[name] <= hi


@pytest.mark.parametrize("robot", ROBOTS)
@pytest.mark.parametrize("squash", ["tanh", "clip"])
def test_values_stay_in_range_for_random_and_extreme_genes(robot, squash):
    body = make_body(robot, squash)
    rng = np.random.default_rng(0)
    samples = [rng.normal(0, 3, body.n_genes) for _ in range(50)]
    samples += [np.full(body.n_genes, 1e6), np.full(body.n_genes, -1e6),
                rng.choice([-1e6, 1e6], body.n_genes)]
    for genes in samples:
        values = body.physical(genes)
        for name, (lo, hi) in body.ranges.items():
            assert lo - 1e-12 <= values[name] <= hi + 1e-12, (name, values[name], lo, hi)


@pytest.mark.parametrize("robot", ROBOTS)
def test_extreme_genes_give_a_loadable_robot(robot, client, tmp_path):
    body = make_body(robot)
    for sign in (1.0, -1.0):
        uid = load(client, body.mjcf(np.full(body.n_genes, sign * 1e6)), tmp_path)
        hinges = [info for info in links(client, uid).values() if info["type"] == pb.JOINT_REVOLUTE]
        n_active = sum(1 for info in hinges if not info["joint"].startswith("ignore"))
        assert n_active == registered(robot).task.n_actions


def ours_and_reference(client: int, tmp_path, robot: str, reference_file: str):
    """Links of the zero-gene body and of pybullet_data's hand-designed file."""
    body = make_body(robot)
    ours = links(client, load(client, body.mjcf(body.zeros()), tmp_path))
    pb.resetSimulation(physicsClientId=client)
    ref_uid = pb.loadMJCF(os.path.join(pybullet_data.getDataPath(), "mjcf", reference_file),
                          physicsClientId=client)[0]
    return ours, links(client, ref_uid)


def test_zero_gene_walker_is_walker2d_xml(client, tmp_path):
    ours, reference = ours_and_reference(client, tmp_path, "walker", "walker2d.xml")
    assert ours.keys() == reference.keys()
    for name, ref in reference.items():
        mine = ours[name]
        assert mine["joint"].split("_")[0] == ref["joint"].split("_")[0], name
        assert mine["limits"] == pytest.approx(ref["limits"], abs=1e-6), name
        assert mine["mass"] == pytest.approx(ref["mass"], rel=1e-9), name
        assert mine["com"] == pytest.approx(ref["com"], abs=1e-9), name


def test_zero_gene_cheetah_matches_half_cheetah_xml(client, tmp_path):
    """Joint pivots and limits equal; total mass within 1 % (38.35 vs 38.19 kg)."""
    ours, reference = ours_and_reference(client, tmp_path, "cheetah", "half_cheetah.xml")
    hinges = [n for n, i in reference.items() if i["joint"] in
              ("bthigh", "bshin", "bfoot", "fthigh", "fshin", "ffoot")]
    assert len(hinges) == 6
    for name in hinges:
        assert ours[name]["limits"] == pytest.approx(reference[name]["limits"], abs=1e-6)
        assert ours[name]["com"] == pytest.approx(reference[name]["com"], abs=1e-6)  # pivots
    total = sum(i["mass"] for i in ours.values())
    ref_total = sum(i["mass"] for i in reference.values())
    assert total == pytest.approx(ref_total, rel=0.01)
    assert ours["torso"]["com"] == pytest.approx(reference["torso"]["com"], abs=1e-6)


@pytest.mark.parametrize("robot", ["chain7", "chain13"])
def test_zero_gene_chain_is_a_straight_line_of_identical_elements(robot, client, tmp_path):
    body = make_body(robot)
    uid = load(client, body.mjcf(body.zeros()), tmp_path)
    elements = registered(robot).task.contact_links
    info = links(client, uid)
    masses = [info[name]["mass"] for name in elements]
    assert masses == pytest.approx([masses[0]] * len(elements), rel=1e-9)
    expected = math.pi * 0.05**2 * 0.5 + 4 / 3 * math.pi * 0.05**3  # capsule, density 1000
    assert masses[0] == pytest.approx(1000 * expected, rel=1e-6)
    coms = np.array([info[name]["com"] for name in elements])
    assert np.allclose(coms[:, 2], 0.3) and np.allclose(coms[:, 1], 0.0)
    assert sorted(np.round(coms[:, 0], 9)) == pytest.approx(
        [0.5 * (i - len(elements) // 2) for i in range(len(elements))])
    hinge_limits = [i["limits"] for i in info.values() if i["type"] == pb.JOINT_REVOLUTE
                    and not i["joint"].startswith("ignore")]
    assert hinge_limits == [(0.0, 0.0)] * (len(elements) - 1)


def test_longer_thighs_give_a_taller_walker(client, tmp_path):
    body = make_body("walker")
    genes = body.zeros()
    genes[body.gene_names.index("thigh_length")] = 2.0
    uid = load(client, body.mjcf(genes), tmp_path)
    torso = links(client, uid)["torso"]["com"][2]
    assert body.physical(genes)["thigh_length"] == pytest.approx(0.45 * (1 + 0.2 * math.tanh(2)))
    assert torso == pytest.approx(1.25 + 0.45 * 0.2 * math.tanh(2.0), abs=1e-6)


def test_chain_angles_are_relative_to_the_previous_element():
    body = make_body("chain7")
    genes = body.zeros()
    for name in ("fbody1_angle", "fbody2_angle"):
        genes[body.gene_names.index(name)] = 10.0  # squashed to ~1 -> +135° each
    xml = body.mjcf(genes)
    # fbody2 starts at fbody1's end, which points at 135°; fbody2 turns a further 135° (270°)
    turn = 0.75 * math.pi * math.tanh(10.0)
    start = (0.25 + 0.5 * math.cos(turn), 0.5 * math.sin(turn))
    end = (start[0] + 0.5 * math.cos(2 * turn), start[1] + 0.5 * math.sin(2 * turn))
    tip = end[1] + 0.5 * math.sin(2 * turn)  # fbody3 goes on in fbody2's direction
    lift = 0.3 - min(0.0, start[1], end[1], tip)
    assert f'{end[0]:.6f} 0.000000 {end[1] + lift:.6f}" name="fbody2"' in xml


def test_joint_limits_move_about_the_range_midpoint():
    body = make_body("walker", squash="clip")
    genes = body.zeros()
    genes[body.gene_names.index("foot_joint_lower")] = 1.0
    genes[body.gene_names.index("foot_joint_upper")] = -1.0
    values = body.physical(genes)
    assert values["foot_joint_lower"] == pytest.approx(-54.0)  # mid 0 - 1.2 * 45
    assert values["foot_joint_upper"] == pytest.approx(36.0)  # mid 0 + 0.8 * 45


def test_tanh_and_clip_agree_on_zero_and_differ_inside():
    tanh, clip = make_body("cheetah", "tanh"), make_body("cheetah", "clip")
    assert tanh.physical(tanh.zeros()) == clip.physical(clip.zeros()) == tanh.defaults
    genes = np.full(34, 0.5)
    assert tanh.physical(genes)["torso_length"] == pytest.approx(1 + 0.2 * math.tanh(0.5))
    assert clip.physical(genes)["torso_length"] == pytest.approx(1.1)


@pytest.mark.parametrize("bad, message", [
    (np.zeros(13), "walker: expected 14 body genes, received shape (13,)"),
    (np.r_[np.zeros(13), np.nan], "walker: body gene 13 (foot_radius) is nan"),
    (np.r_[np.inf, np.zeros(13)], "walker: body gene 0 (torso_length) is inf"),
])
def test_bad_genes_get_one_clear_message(bad, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        make_body("walker").physical(bad)


def test_unknown_robot_and_squash_are_named():
    with pytest.raises(ValueError, match="unknown robot 'hexapod'; registered: chain13, chain7, "
                       "cheetah, walker"):
        make_body("hexapod")
    with pytest.raises(ValueError, match="unknown body squash 'sigmoid'; allowed: tanh, clip"):
        make_body("walker", "sigmoid")


def test_gene_table_command_prints_every_gene_and_rejects_bad_genes(capsys):
    from coevolve.body.__main__ import main

    assert main(["cheetah"]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 2 + 34 and "| 33 | ffoot_radius |" in out
    assert main(["walker", "--genes", "1,2"]) == 2
    assert "walker: expected 14 body genes" in capsys.readouterr().err


def test_numbers_are_written_as_the_released_generator_writes_each_one():
    """6 decimals each, and a number that rounds to zero from below is written 0.000000."""
    rng = np.random.default_rng(3)
    tricky = [-0.0, 0.0, -4e-7, -5e-7, -6e-7, 5e-7, -10.0, -100.0000004, 1e6, -2.5e-6]
    for xs in [tricky, *rng.normal(0, 1, (200, 3)).tolist(), *(rng.normal(0, 1e-6, 7).tolist()
                                                              for _ in range(200))]:
        assert fmt(*xs) == " ".join(f"{x:.6f}".replace("-0.000000", "0.000000") for x in xs)
