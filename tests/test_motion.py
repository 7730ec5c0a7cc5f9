"""The chain terms of cablespan.geometry.model.motion on a device whose chain joints'
children are frames: the single-link device of admissible ranges (the cause of the
``KeyError`` of `chain_terms`), against the full device's terms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from cablespan.geometry.design.admissible import single_link_device
from cablespan.geometry.model.motion import SweepMotion, chain_bounds, chain_terms
from cablespan.geometry.model.sweep import JointSweep
from cablespan.geometry.options import DeviceLimits
from cablespan.service.documents import directory_resolver, parse_urdf_device

ARM = Path(__file__).resolve().parent.parent / "examples" / "arm" / "arm.urdf"


def arm_sweep() -> JointSweep:
    entry = parse_urdf_device(ARM.read_text(), directory_resolver(ARM.parent), DeviceLimits())
    return entry.sweep


def test_chain_terms_name_the_joints_by_their_child_links_on_the_full_device():
    sweep = arm_sweep()
    device = sweep.device
    ell = device.link_index["finger_a"]
    motion = SweepMotion(sweep)
    dims = np.flatnonzero(motion.coeffs[ell] > 0)
    assert [sweep.names[c] for c in dims] == ["turn", "tilt", "finger_a"]
    children, axes, revolute, bound = chain_terms(sweep, ell, dims, motion.coeffs[ell])
    joints, axes_j, revolute_j, bound_j = chain_bounds(sweep, ell, dims, motion.coeffs[ell])
    assert [device.links[k].name for k in children] == ["boom", "gripper", "finger_a"]
    assert [device.joints[j].name for j in joints] == ["turn", "tilt", "finger_a"]
    np.testing.assert_array_equal(revolute, [True, True, False])
    np.testing.assert_array_equal(revolute_j, revolute)
    np.testing.assert_array_equal(axes, axes_j)
    np.testing.assert_array_equal(bound, bound_j)
    # A joint's frame is its child link's: the same placements either way.
    q = np.random.default_rng(1).uniform(sweep.lower, sweep.upper, size=(5, 3))
    np.testing.assert_array_equal(
        sweep.link_transforms(q)[:, children], device.joint_transforms(q)[:, joints]
    )
    # M: the lever of each revolute joint (its motion coefficient), 1 where a revolute
    # joint turns the prismatic axis below it, 0 on the prismatic diagonal.
    c_turn, c_tilt = motion.coeffs[ell][dims[:2]]
    lever = 1.0 + 1e-12
    expected = np.array([[c_turn, c_tilt, 1.0], [c_tilt, c_tilt, 1.0], [1.0, 1.0, 0.0]]) * lever
    np.testing.assert_allclose(bound, expected, rtol=0, atol=0)


def test_on_the_single_link_device_chain_bounds_keep_the_joint_frames():
    """The other links are frames there: `chain_terms` cannot name them by a link
    index (it used to raise KeyError: 'boom') and returns None, the motion bound alone;
    `chain_bounds` gives the same terms as on the full device."""
    sweep = arm_sweep()
    device = sweep.device
    full = SweepMotion(sweep)
    for name in ("gripper", "finger_a"):
        ell = device.link_index[name]
        sub = JointSweep(single_link_device(device, ell), (sweep.lower, sweep.upper))
        motion = SweepMotion(sub)
        np.testing.assert_array_equal(motion.coeffs[0], full.coeffs[ell])
        dims = np.flatnonzero(motion.coeffs[0] > 0)
        assert chain_terms(sub, 0, dims, motion.coeffs[0]) is None
        joints, axes, revolute, bound = chain_bounds(sub, 0, dims, motion.coeffs[0])
        ref = chain_bounds(sweep, ell, dims, full.coeffs[ell])
        assert joints == ref[0]
        np.testing.assert_array_equal(axes, ref[1])
        np.testing.assert_array_equal(revolute, ref[2])
        np.testing.assert_array_equal(bound, ref[3])
        q = np.random.default_rng(2).uniform(sweep.lower, sweep.upper, size=(4, 3))
        np.testing.assert_allclose(
            sub.device.joint_transforms(q)[:, joints],
            device.joint_transforms(q)[:, joints],
            rtol=0,
            atol=0,
        )
    # finger_b moves with the coordinate finger_a through its mimic joint, which is
    # not on its chain: no chain terms on either device (the motion bound alone).
    ell = device.link_index["finger_b"]
    sub = JointSweep(single_link_device(device, ell), (sweep.lower, sweep.upper))
    dims = np.flatnonzero(full.coeffs[ell] > 0)
    assert [sweep.names[c] for c in dims] == ["turn", "tilt", "finger_a"]
    assert chain_bounds(sub, 0, dims, full.coeffs[ell]) is None
    assert chain_bounds(sweep, ell, dims, full.coeffs[ell]) is None
