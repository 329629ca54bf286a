"""The compiled refinement against the torch one, step for step (same starts, float64, to 1e-12), and its own
behaviours: arms per target of mixed field shapes at B >= 512, per-axis tolerances, a time limit, NumPy inputs."""

import math

import numpy as np
import pytest
import torch

from graphmatic_pl.ik import JointLimits, refine
from graphmatic_pl.ik.refine import ROUND, tolerances
from graphmatic_pl.kinematics.family import DHTable
from graphmatic_pl.kinematics.jacobian import rotation_log
from tests.ik.test_refine import FIELDS, angles, arm, perturbed, product_targets

pytestmark = pytest.mark.skipif(not __import__("graphmatic_pl.ik.compiled").ik.compiled.AVAILABLE,
                                reason="numba is not installed")


def both(theta, position, rotation, dh, limits=None, **kw):
    return (refine(theta, position, rotation, dh, limits, backend="compiled", **kw),
            refine(theta, position, rotation, dh, limits, backend="torch", **kw))


def assert_same(a, b, atol=1e-12):
    assert torch.equal(a.converged, b.converged)
    assert torch.equal(a.iterations, b.iterations)
    np.testing.assert_allclose(a.theta.numpy(), b.theta.numpy(), rtol=0, atol=atol)
    np.testing.assert_allclose(a.start.numpy(), b.start.numpy(), rtol=0, atol=0)
    np.testing.assert_allclose(a.pos_err.numpy(), b.pos_err.numpy(), rtol=0, atol=atol)
    np.testing.assert_allclose(a.rot_err.numpy(), b.rot_err.numpy(), rtol=0, atol=atol)


def problem(family="dof6", size=600, degrees=10.0, seed=3):
    fam, table, dh = arm(family, seed=seed)
    truth = angles(size, fam.dof, seed=seed + 1)
    position, rotation = product_targets(table, truth)
    return fam, table, dh, truth, position, rotation, perturbed(truth, degrees, seed=seed + 2)


def test_compiled_and_torch_agree_step_for_step_with_limits_and_without():
    fam, _, dh, _, position, rotation, start = problem()
    limits = JointLimits.of_family(fam)
    for lim, tol in ((limits, {}), (None, {}), (limits, {"pos_tol": (1e-4,) * 3, "rot_tol": (1e-4,) * 3})):
        a, b = both(start, position, rotation, dh, lim, **tol)
        assert a.converged.float().mean() > 0.99 and a.iterations.float().mean() >= 2
        assert_same(a, b)
    # the starts wrap into the limits (the family's periodic joints), outside [0, 2 pi)
    wrapped = refine(start + 4 * math.pi, position, rotation, dh, limits, max_iterations=0)
    assert (wrapped.start >= limits.lower).all() and (wrapped.start < limits.lower + 2 * math.pi).all()


def test_one_arm_per_target_and_mixed_field_shapes_at_a_large_batch():
    """B >= 512 (the size from which the old torch path raised on mixed shapes) with a (B, n) field beside (n,)
    ones, on both paths, equal to the same arms spelled out per row; and arms that really differ per target."""
    fam, table, dh, truth, _, _, start = problem(size=520)
    rng = np.random.default_rng(0)
    # a and theta_off per target, d and alpha shared: each field is indexed with its own stride
    per_target = {"a": np.stack([fam.dh_table(fam.sample_link_lengths(rng)).a for _ in range(520)]),
                  "theta_off": table.theta_off + rng.uniform(-0.3, 0.3, (520, fam.dof))}
    mixed = {k: torch.tensor(per_target[k]) if k in per_target else dh[k] for k in FIELDS}
    full = {k: v.expand(520, -1).contiguous() for k, v in mixed.items()}
    tables = [DHTable(**{k: v[i].numpy() for k, v in full.items()}) for i in range(520)]
    poses = [product_targets(tb, th[None]) for tb, th in zip(tables, truth)]
    position, rotation = torch.cat([p for p, _ in poses]), torch.cat([r for _, r in poses])
    limits = JointLimits.of_family(fam)
    a, b = both(start, position, rotation, mixed, limits)
    assert a.converged.float().mean() > 0.99
    assert_same(a, b)
    assert_same(a, refine(start, position, rotation, full, limits, backend="compiled"), atol=0)
    assert_same(b, refine(start, position, rotation, full, limits, backend="torch"), atol=0)
    # one arm for all would not reach these targets from these starts in the same way
    shared = refine(start, position, rotation, dh, limits)
    assert not torch.equal(shared.theta, a.theta)


def test_unreachable_targets_and_no_iterations_agree():
    fam, _, dh, _, position, rotation, start = problem(size=64)
    limits = JointLimits.of_family(fam)
    far = position * 5 + 10  # beyond the reach of the arm
    a, b = both(start, far, rotation, dh, limits)
    assert not a.converged.any() and torch.isfinite(a.theta).all() and torch.isfinite(a.pos_err).all()
    # no closer than the reach allows, and no farther than the start (the angles kept are the closest found); the
    # two paths are not compared here: stretched towards the target the arm is singular, and after many rejected
    # steps the roundings of the two solvers lead to different (equally far) stretched poses
    reach = float((dh["a"].abs() + dh["d"].abs()).sum())
    begun = refine(start, far, rotation, dh, limits, max_iterations=0)
    for sol in (a, b):
        assert (sol.pos_err >= far.norm(dim=-1) - reach).all() and (sol.pos_err <= begun.pos_err + 1e-12).all()
    a, b = both(start, position, rotation, dh, limits, max_iterations=0)
    assert (a.iterations == 0).all() and torch.equal(a.theta, a.start)
    assert_same(a, b)


def test_per_axis_tolerances_hold_per_axis():
    """A free axis (inf) is not refined: a tolerance on x, y only and on the tool's z axis only, checked per
    component of the pose error of the returned angles, evaluated independently."""
    fam, table, dh, _, position, rotation, start = problem(size=200, degrees=10)
    limits = JointLimits.of_family(fam)
    pos_tol, rot_tol = (1e-4, 1e-4, math.inf), (math.inf, math.inf, 1e-4)
    a, b = both(start, position, rotation, dh, limits, pos_tol=pos_tol, rot_tol=rot_tol)
    # the same steps and verdicts; the angles only to 1e-4 rad: with free axes J_w has a null space that only the
    # damping fixes, and there the two solvers' roundings (cond x 1e-16) are not damped out
    assert_same(a, b, atol=1e-4)
    p, r = product_targets(table, a.theta)
    err = torch.cat([position - p, rotation_log(rotation @ r.transpose(1, 2))[0]], dim=1)
    ok = (err[:, :2].abs() <= 1e-4).all(-1) & (err[:, 5].abs() <= 1e-4)
    assert torch.equal(ok, a.converged) and a.converged.float().mean() > 0.7
    # a free axis really is free: the z position is not held
    assert (err[:, 2].abs() > 1e-3).any()
    assert tolerances(1e-3, (1e-2, 1e-2, 1e-2)) == (pytest.approx(np.array([1e-3] * 3 + [1e-2] * 3)), True)
    with pytest.raises(ValueError, match="frees one axis"):
        refine(start, position, rotation, dh, pos_tol=math.inf)
    with pytest.raises(ValueError, match=r"pos_tol \(1.0, 2.0\): expected a tolerance > 0, or 3"):
        refine(start, position, rotation, dh, pos_tol=(1.0, 2.0))


def test_a_time_limit_stops_the_batch_between_rounds():
    fam, _, dh, _, position, rotation, start = problem(size=300, degrees=30)
    limits = JointLimits.of_family(fam)
    free = refine(start, position, rotation, dh, limits, pos_tol=1e-9, rot_tol=1e-9)
    for backend in ("compiled", "torch"):
        # a limit never reached: the compiled path runs in rounds of ROUND iterations, each continuing where the
        # last stopped, to the angles of one uninterrupted run
        late = refine(start, position, rotation, dh, limits, pos_tol=1e-9, rot_tol=1e-9, time_limit=60.0,
                      backend=backend)
        assert_same(free, late)
        rushed = refine(start, position, rotation, dh, limits, pos_tol=1e-9, rot_tol=1e-9, time_limit=1e-9,
                        backend=backend)
        # out of time at the first look: compiled before its first round, torch after its first iteration
        assert rushed.iterations.max() <= (0 if backend == "compiled" else 1)
        assert rushed.converged.sum() < free.converged.sum()
    assert free.iterations.max() > 2 * ROUND  # so that the rounds above were several
    with pytest.raises(ValueError, match="time_limit 0: expected seconds > 0"):
        refine(start, position, rotation, dh, time_limit=0)


def test_numpy_inputs_and_a_dh_table_give_the_tensors_result():
    fam, table, dh, _, position, rotation, start = problem(size=40)
    limits = JointLimits.of_family(fam)
    a = refine(start, position, rotation, dh, limits)
    b = refine(start.numpy(), position.numpy(), rotation.numpy(), table, limits)
    assert_same(a, b, atol=0)
    one = refine(start[:1].float(), position[:1], rotation[:1], table, limits)  # float32 starts are converted
    assert one.theta.dtype == torch.float64 and one.converged.item()
    with pytest.raises(ValueError, match="backend 'numba': expected one of auto, compiled, torch"):
        refine(start, position, rotation, dh, backend="numba")


def test_a_prepared_refiner_gives_refines_result_one_target_at_a_time_and_in_batches():
    from graphmatic_pl.ik import Refiner

    fam, table, dh, _, position, rotation, start = problem(size=30)
    limits = JointLimits.of_family(fam)
    batch = refine(start, position, rotation, dh, limits, pos_tol=1e-5, rot_tol=1e-5)
    refiner = Refiner(table, limits, pos_tol=1e-5, rot_tol=1e-5)
    for b in range(0, 30, 4):
        one = refiner(start[b].numpy(), position[b].numpy(), rotation[b].numpy())
        assert one.theta.shape == (6,) and bool(one.converged) == bool(batch.converged[b])
        assert int(one.iterations) == int(batch.iterations[b])
        np.testing.assert_allclose(one.theta, batch.theta[b].numpy(), rtol=0, atol=0)
        assert float(one.pos_err) == float(batch.pos_err[b])
    every = refiner(start.numpy(), position.numpy(), rotation.numpy())
    np.testing.assert_array_equal(every.theta, batch.theta.numpy())
    with pytest.raises(ValueError, match="Refiner: expected the D-H rows of one arm"):
        Refiner({k: v.expand(3, -1) for k, v in dh.items()})


def test_the_fast_turn_modulo_is_pythons_modulo_bit_for_bit():
    """The compiled passes' ``x % 2 pi`` without fmod on [-2 pi, 4 pi) against Python's ``%``: the same float, at
    the ends of each interval (one ulp either side), inside them, beyond them, and for NaN and infinities."""
    from graphmatic_pl.ik.compiled import _turn_mod

    turn = 2 * math.pi
    edges = [-2 * turn, -turn, 0.0, turn, 2 * turn, 3 * turn]
    values = [v for e in edges for v in (np.nextafter(e, -np.inf), e, np.nextafter(e, np.inf))]
    values += list(np.random.default_rng(0).uniform(-5 * turn, 6 * turn, 2000)) + [-1e-300, 1e-300, 123456.789, -0.0]
    for x in values:  # the same bits (== would take -0.0 for +0.0)
        assert np.float64(_turn_mod(float(x))).tobytes() == np.float64(float(x) % turn).tobytes(), x
    assert math.isnan(_turn_mod(math.nan)) and math.isnan(_turn_mod(math.inf)) and math.isnan(_turn_mod(-math.inf))


def test_the_test_runs_warm_up_reaches_every_kernel_the_package_compiles(monkeypatch):
    """tests/conftest.py's warm-up (numba_kernels) calls every numba kernel of the package that Python calls (the
    helpers the kernels call are compiled into them) but those it leaves named below, so that a kernel added later
    is not compiled by both workers of the first run unnoticed. Each such kernel is wrapped to record its calls
    (whatever this process compiled before), then the warm-up's groups run."""
    import numba.core.registry

    from graphmatic_pl.ik import analytic, compiled, solutions
    from tests.conftest import _KERNEL_GROUPS

    left = {"_spread_parallel"}  # the farthest-point selection over 16 or more poses: no fast-set test asks for it
    if not analytic.AVAILABLE:  # the analytic pass's kernels run only with EAIK (the `analytic` extra)
        left |= {"_sets_serial", "_sets_parallel", "_pose_serial"}
    kernels = {(module, name): value for module in (compiled, analytic, solutions)
               for name, value in vars(module).items() if isinstance(value, numba.core.registry.CPUDispatcher)}
    assert {"refine_serial", "refine_parallel", "_sets_parallel", "_distinct_serial"} <= {k[1] for k in kernels}
    inside = {name for kernel in kernels.values() for name in kernel.py_func.__code__.co_names}
    called: set[str] = set()

    def recording(name, kernel):
        def call(*args):
            called.add(name)
            return kernel(*args)
        return call

    for (module, name), kernel in kernels.items():
        if kernel.py_func.__name__ not in inside:  # a kernel Python calls, not a helper compiled into another
            monkeypatch.setattr(module, name, recording(name, kernel))
    for group in _KERNEL_GROUPS:
        group()
    outside = {name for (_, name), kernel in kernels.items() if kernel.py_func.__name__ not in inside}
    assert sorted(outside - called - left) == []
