"""A run's options (woodgen.simulation.options): one frozen, validated object,
physics calibration apart from numerics, defaults equal to the values the
simulation was tuned with, passed down to the run, the equilibrium solver and the
moisture field; the environment read at one edge only."""

import contextlib
import dataclasses

import numpy as np
import pytest

from woodgen.errors import BudgetExceeded, SpecError, SpecTypeError, WoodgenError
from woodgen.simulation.options import Calibration, Numerics, Options, options_from_environment
from woodgen.spec import Spec


def test_defaults_are_the_tuned_values():
    """The values the simulation was calibrated and tuned with (formerly module
    constants and SolverOptions defaults)."""
    cal, num = Calibration(), Numerics()
    assert cal.mechanosorptive == 20.0 and cal.latewood_shrink == 0.9
    assert num.batch_q == 0.9 and num.tolerance == 5e-3 and num.teeth is None
    assert num.float32_above == 300_000
    assert num.direct_max_nodes == 1_200_000 and num.metis_min_nodes == 20_000
    assert num.moisture_process is None and num.direct is None
    assert num.mech_step_days == 365.25 / 12 and num.moisture_substep_days == 20.0
    assert (num.regularisation, num.recycle_vectors, num.refactor_iterations, num.refactor_breaks,
            num.stale_factor) == (3e-7, 8, 10, 10, 1.5)
    assert (num.patch_sweeps, num.patch_depth, num.patch_depth_fine, num.patch_fine_above) == (6, 7, 10, 100_000)
    assert num.candidate_margin == 1e-6 and num.max_rounds == 5000 and num.step_budget == 5000
    assert Options() == Options(Calibration(), Numerics())


def test_physics_and_numerics_are_apart():
    cal = {f.name for f in dataclasses.fields(Calibration)}
    num = {f.name for f in dataclasses.fields(Numerics)}
    assert cal == {"mechanosorptive", "latewood_shrink"}
    assert not cal & num
    assert {"tolerance", "batch_q", "step_budget", "moisture_process", "direct_max_nodes"} <= num


def test_options_are_frozen_checked_and_built_from_flat_names():
    opt = Options()
    with pytest.raises(dataclasses.FrozenInstanceError):
        opt.numerics.recycle_vectors = 0
    with pytest.raises(dataclasses.FrozenInstanceError):
        opt.numerics = Numerics()
    o = Options.of(mechanosorptive=0.0, tolerance=1e-4, step_budget=10)
    assert o.calibration.mechanosorptive == 0.0 and o.numerics.tolerance == 1e-4
    assert o.numerics.step_budget == 10 and o.calibration.latewood_shrink == 0.9
    assert o.numerics.section_budget(3, 2000) == 60 and o.numerics.section_budget(3, 500) == 30
    assert o.replace(tolerance=2e-4).numerics.tolerance == 2e-4 and o.numerics.tolerance == 1e-4
    bad = [({"recycle_vectors": -1}, SpecError), ({"mech_step_days": 0.0}, SpecError),
           ({"tolerance": 0.0}, SpecError), ({"batch_q": 1.5}, SpecError), ({"teeth": 0}, SpecError),
           ({"step_budget": 0}, SpecError), ({"mechanosorptive": -1.0}, SpecError),
           ({"latewood_shrink": float("nan")}, SpecError), ({"batch_q": True}, SpecTypeError),
           ({"moisture_process": "no"}, SpecTypeError), ({"creep_scheme": "implicit"}, SpecError),
           ({"no_such_option": 1}, SpecError)]
    for kw, err in bad:
        with pytest.raises(err) as e:
            Options.of(**kw)
        assert "\n" not in str(e.value)
    with pytest.raises(SpecTypeError):
        Options(numerics=Calibration())
    with pytest.raises(SpecTypeError, match="simulate: options must be"):
        import woodgen

        woodgen.simulate(Spec(nodes=2000, sections=1), options=Numerics())
    assert Numerics().depth(1000) == Numerics().patch_depth
    assert Numerics().depth(10 ** 6) == Numerics().patch_depth_fine


def test_environment_is_read_only_at_the_edge(monkeypatch):
    """WOODGEN_MOISTURE_PROCESS chooses the moisture-process option where options
    are made from the environment (simulate without options), and nowhere else:
    a run given options ignores it."""
    from woodgen.simulation.run import Simulation

    assert options_from_environment({"WOODGEN_MOISTURE_PROCESS": "0"}) == Options.of(moisture_process=False)
    monkeypatch.setenv("WOODGEN_MOISTURE_PROCESS", "1")
    assert options_from_environment().numerics.moisture_process is True
    sim = Simulation(Spec(nodes=2000, sections=1, years=0.1, seed=2), options=Options.of(moisture_process=False))
    with contextlib.ExitStack() as stack:
        sim.start(stack)
        assert not sim.drying.parallel


def test_the_run_hands_its_options_down():
    """The run, the equilibrium solver and the moisture field all use the options
    they are given: here every choice moved away from its default."""
    from woodgen.simulation.run import Simulation

    opt = Options.of(tolerance=1e-3, direct=False, direct_max_nodes=0, float32_above=0, teeth=1,
                     mechanosorptive=5.0, latewood_shrink=1.0, moisture_process=False)
    sim = Simulation(Spec(nodes=2000, sections=1, years=0.2, seed=2), options=opt)
    assert sim.solver.numerics is opt.numerics and sim.solver.tolerance == 1e-3 and not sim.solver.direct
    assert sim.moisture.numerics is opt.numerics
    assert sim.ms_coef == 5.0 and sim.fdt == np.float32 and (sim.sp.n_teeth == 1).all()
    res = sim.run()
    assert res.solver_stats["preconditioner"] == "amg" and res.tolerance == 1e-3
    assert res.states[-1].positions.dtype == np.float32


def test_the_budget_stops_a_run_naming_section_and_budget():
    """A tiny iteration budget stops the run in its first Section with one
    BudgetExceeded line naming the Section and the budget. Debarked: the bare
    wood dries (and loads the lattice) from the first Section; in bark the first
    loaded Section comes later (the next test)."""
    import woodgen

    spec = Spec(nodes=2000, sections=3, years=1, seed=2, bark="off")
    opt = Options.of(step_budget=1, moisture_process=False)
    with pytest.raises(BudgetExceeded) as e:
        woodgen.simulate(spec, options=opt)
    msg = str(e.value)
    n_nodes = woodgen.simulation.lattice_for(spec).n_nodes
    budget = opt.numerics.section_budget(4, n_nodes)  # four monthly steps a Section
    assert budget == int(4 * n_nodes / 1000)
    assert isinstance(e.value, WoodgenError) and "\n" not in msg
    assert msg.startswith("Section 1:") and f"budget of {budget:,} " in msg and "step_budget = 1 " in msg
    assert e.value.section == 1 and e.value.budget == budget


def test_the_budget_stops_the_default_log_in_bark_at_its_first_loaded_section():
    """The default log (in bark, which slows the drying): the same one-line
    BudgetExceeded naming the Section it stopped in and the budget, and the run of
    the Sections before it, at the same ages, completes within the budget."""
    import woodgen

    spec = Spec(nodes=2000, sections=3, years=1, seed=2)
    assert spec.resolved_bark() is not None
    opt = Options.of(step_budget=1, moisture_process=False)
    with pytest.raises(BudgetExceeded) as e:
        woodgen.simulate(spec, options=opt)
    msg, k = str(e.value), e.value.section
    budget = opt.numerics.section_budget(4, woodgen.simulation.lattice_for(spec).n_nodes)
    assert isinstance(e.value, WoodgenError) and "\n" not in msg
    assert 1 <= k <= spec.sections and msg.startswith(f"Section {k}:")
    assert f"budget of {budget:,} " in msg and e.value.budget == budget
    if k > 1:
        before = spec.replace(sections=k - 1, years=spec.years * (k - 1) / spec.sections)
        res = woodgen.simulate(before, options=opt)
        assert len(res.states) == k
