"""The drying and cracking simulation: kernels, breaking, the physics
the issue asks for (homothetic shrink, radial checks, sapwood vs heartwood,
surface-first drying cracks, localisation, ring shakes), determinism."""

import numpy as np
import pytest

import woodgen
import twins.simulation as T
from woodgen.simulation import _event_kernels as EK
from woodgen.simulation import _solver_kernels as SK
from woodgen.simulation.lattice import build_lattice, lattice_for
from woodgen.simulation.moisture import emc_at
from woodgen.simulation.options import Numerics, Options
from woodgen.spec import Spec

TOLERANCE = Numerics().tolerance


# ---------------------------------------------------------------- kernels ----

# (the `small` lattice fixture is in conftest.py; every kernel against its
# numpy twin: tests/twins/simulation.py)


@pytest.mark.slow
def test_event_bookkeeping_kernel_matches_its_twin(small):
    """The event's tooth steps and breaks (EK.step_springs) do what the numpy
    statements they replaced do, to the bit: stages, broken springs and their
    Section, stiffness, denominators, the drops and the event queue; and the
    seeds of the local update are the springs' distinct nodes, sorted."""
    from woodgen.simulation import softening as SW

    lat, solver, k, g = small
    ms = lat.n_springs
    rng = np.random.default_rng(7)
    mu, teeth = SW.sawtooth(SW.work_target(lat) * 40.0, 8)  # tough enough to soften
    assert (teeth > 1).all()
    stage = rng.integers(0, 8, ms).astype(np.int32)
    stage = np.minimum(stage, teeth - 1).astype(np.int32)
    stage[:50] = teeth[:50] - 1  # these break
    sel = np.unique(np.concatenate([np.arange(0, 80), rng.choice(ms, 60, replace=False)])).astype(np.int64)
    k0 = lat.stiffness.copy()
    psi = rng.uniform(0.7, 1.0, ms)
    d_now = rng.uniform(1.0, 3.0, ms)
    den = rng.uniform(1e-6, 1e-5, ms)
    slot, cand, cf, tree, rbuf = EK.event_queue(ms)
    cf[:] = 0.0  # the slots no candidate fills stay equal in both copies
    u = rng.normal(0, 1e-5, (lat.n_nodes, 2))
    n_c = EK.ramp_candidates(u, u, lat.springs, solver.n, g, g, 0.0, den, np.zeros(ms, bool), -10.0,
                            slot, cand, cf, tree, rbuf, 0)
    assert n_c > 0
    state = dict(stage=stage, broken=np.zeros(ms, bool), break_section=np.full(ms, -1, np.int32),
                 slot=slot, cf=cf, tree=tree, k=k0 * 0.9, k_eff=k0 * 0.9 * psi, d_now=d_now, den=den,
                 drops=np.zeros(ms))
    a = {name: v.copy() for name, v in state.items()}
    b = {name: v.copy() for name, v in state.items()}
    out = []
    for fn, st in ((EK.step_springs, a), (T.step_springs_np, b)):
        out.append(fn(sel, 5, st["stage"], teeth, st["broken"], st["break_section"], st["slot"], st["cf"],
                      st["tree"], st["k"], k0, st["k_eff"], psi, mu, st["d_now"], st["den"],
                      lat.rest_length, g, lat.break_strain, st["drops"]))
    assert out[0] == out[1] and out[0][0] >= 50 and out[0][1] > 0
    for name in state:  # (the queue's unused slots are uninitialised: NaN may be among them)
        assert np.array_equal(a[name], b[name], equal_nan=True), name
    assert (a["k"][a["broken"]] == 0).all() and (a["break_section"][a["broken"]] == 5).all()
    assert (a["drops"][:len(sel)] > 0).all()
    assert np.array_equal(EK.event_seeds(sel, lat.springs), np.unique(lat.springs[sel].ravel()))


def test_assembled_matrix_is_the_force_operator(small):
    lat, solver, k, g = small
    a = solver.pattern.assemble(k)
    u = np.random.default_rng(2).normal(0, 1e-5, (lat.n_nodes, 2))
    # F(u) = B^T k g - K u
    f = T.nodal_forces_np(u, lat.springs, solver.n, k, g).ravel()
    b = SK.load_vector(lat.springs, solver.n, k, g, lat.n_nodes)
    assert np.allclose(f, b - a @ u.ravel(), rtol=0, atol=1e-9 * np.abs(f).max())
    assert abs(a - a.T).max() < 1e-6 * abs(a).max()


def test_csr_assembly_and_load_vector_are_bit_identical_to_their_twins(small):
    """The numba CSR assembly equals the BSR assembly converted to CSR, and the
    numba load vector the bincount one, bit for bit (with broken springs)."""
    lat, solver, k, g = small
    k = k.copy()
    k[::17] = 0.0
    a1 = solver.pattern.assemble(k, solver.reg).tocsr()
    a2 = solver.pattern.assemble_csr(k, solver.reg)
    for name in ("indptr", "indices", "data"):
        assert np.array_equal(getattr(a1, name), getattr(a2, name)), name
    assert np.array_equal(SK.load_vector(lat.springs, solver.n, k, g, lat.n_nodes),
                          T.load_vector_np(lat.springs, solver.n, k, g, lat.n_nodes))


def _queue(u_a, du, lat, solver, g_prev, dg, lam, den, broken, margin=1e300):
    """An event queue (EK.event_queue) filled by EK.ramp_candidates: every intact
    spring with the default margin."""
    slot, cand, cf, tree, rbuf = EK.event_queue(lat.n_springs)
    cnt = EK.ramp_candidates(u_a, du, lat.springs, solver.n, g_prev, dg, lam, den, broken, margin,
                            slot, cand, cf, tree, rbuf, 0)
    return cnt, slot, cand, cf, tree, rbuf


def test_next_event_matches_twin_and_finds_the_first_break(small):
    """The event search over cached ratios and its queue equals its numpy twin
    (which recomputes every ratio from the displacements), in both modes: the ramp
    step to the first spring reaching its limit (it sits exactly at ratio 1
    there), and the batch at a fixed over-limit load; on a subset of candidates;
    and queried further up the ramp, and after a local refresh."""
    lat, solver, k, g = small
    rng = np.random.default_rng(4)
    nn, ms = lat.n_nodes, lat.n_springs
    u_a = rng.normal(0, 1e-8, (nn, 2))
    du = rng.normal(0, 1e-5, (nn, 2))
    g_prev = rng.normal(0, 1e-8, ms)
    dg = rng.normal(0, 1e-6, ms)
    den = lat.rest_length * lat.break_strain
    broken = rng.uniform(size=ms) < 0.05
    cnt, slot, cand, cf, tree, rbuf = _queue(u_a, du, lat, solver, g_prev, dg, 0.1, den, broken)
    assert cnt == (~broken).sum() and np.array_equal(slot[cand[:cnt]], np.arange(cnt))
    args = (u_a, du, lat.springs, solver.n, g_prev, dg, 0.1, den, broken, 0.9)
    r1, s1, sel1, keep = EK.next_event(cand, cf, tree, rbuf, cnt, 0.1, 0.9)
    r2, s2, sel2 = T.next_event_np(*args)
    assert r1 == r2 and s1 == pytest.approx(s2, rel=1e-9) and np.array_equal(sel1, sel2) and keep == 0
    assert r1 < 1.0 and 0.0 < s1 < np.inf and len(sel1) >= 1 and not broken[sel1].any()
    ratio = (SK.spring_extension(u_a + s1 * du, lat.springs, solver.n) - g_prev - (0.1 + s1) * dg) / den
    assert abs(ratio[sel1[0]] - 1.0) < 1e-9
    assert ratio[~broken].max() < 1.0 + 1e-9
    half = 0.5 * s1
    # a subset of candidates (the others counted as broken): the twin restricted to it
    sub = np.sort(rng.choice(np.flatnonzero(~broken), cnt // 3, replace=False))
    out = np.ones(ms, dtype=bool)
    out[sub] = False
    q = _queue(u_a, du, lat, solver, g_prev, dg, 0.1, den, out)
    r1, s1, sel1, _ = EK.next_event(q[2], q[3], q[4], q[5], q[0], 0.1, 0.9)
    r2, s2, sel2 = T.next_event_np(*args, sub)
    assert r1 == r2 and s1 == pytest.approx(s2, rel=1e-9) and np.array_equal(sel1, sel2)
    assert np.isin(sel1, sub).all()
    # the cached ratios follow the ramp: queried further up the load, they equal
    # those recomputed from the advanced displacement
    r1, s1, sel1, _ = EK.next_event(cand, cf, tree, rbuf, cnt, 0.1 + half, 0.9)
    r2, s2, sel2 = T.next_event_np(u_a + half * du, *args[1:6], 0.1 + half, *args[7:])
    assert abs(r1 - r2) < 1e-12 and abs(s1 - s2) < 1e-9 * s2 and np.array_equal(sel1, sel2)
    # a local change: the refreshed springs are searched again, the queue finds the
    # new first event (the twin over everything agrees)
    ptr, spr, nbr = EK.node_spring_index(lat.springs, lat.n_nodes)
    patch = EK.patch_nodes(np.array([7], dtype=np.int64), ptr, nbr, 2, np.zeros(nn, dtype=np.int64), 1)
    u_b = u_a + half * du  # everything at level 0.1 + half, then moved in the patch
    u_b[patch] += rng.normal(0, 3e-8, (len(patch), 2))
    cnt2, n_r = EK.refresh_candidates(cnt, 0, patch, ptr, spr, u_b, du, lat.springs, solver.n, g_prev, dg,
                                     0.1 + half, den, broken, 1e300, slot, cand, cf, tree, rbuf)
    assert cnt2 == cnt and n_r > 0
    r1, s1, sel1, _ = EK.next_event(cand, cf, tree, rbuf, n_r, 0.1 + half, 0.9)
    r2, s2, sel2 = T.next_event_np(u_b, *args[1:6], 0.1 + half, *args[7:])
    if r2 < 1.0:
        assert r1 < 1.0 and abs(s1 - s2) < 1e-9 * s2 + 1e-15 and np.array_equal(sel1, sel2)
    else:
        assert r1 == pytest.approx(r2, rel=1e-12) and np.array_equal(sel1, sel2)
    # over the limit at this load: the batch rule
    u4 = u_a * 4000.0
    cnt, slot, cand, cf, tree, rbuf = _queue(u4, du, lat, solver, g_prev, dg, 0.1, den, broken)
    r1, s1, sel1, keep = EK.next_event(cand, cf, tree, rbuf, cnt, 0.1, 0.9)
    r2, s2, sel2 = T.next_event_np(u4, *args[1:])
    assert r1 == r2 and s1 == s2 == 0.0 and np.array_equal(sel1, sel2)
    ratio = (SK.spring_extension(u4, lat.springs, solver.n) - g_prev - 0.1 * dg) / den
    assert r1 > 1.0 and np.array_equal(sel1, np.flatnonzero(~broken & (ratio >= max(1.0, 0.9 * r1))))
    # the ones over 1 but below the batch threshold are kept for the next search
    over = np.flatnonzero(~broken & (ratio >= 1.0) & (ratio < 0.9 * r1))
    assert keep == len(over) and np.array_equal(np.sort(cand[rbuf[:keep]]), over)
    EK.drop_candidates(sel1, slot, cf, tree)
    assert np.all(cf[3, slot[sel1]] == np.inf) and np.all(cf[0, slot[sel1]] == -np.inf)


def test_refilled_queue_equals_a_fresh_one(small):
    """ramp_candidates rewrites only the leaves and tree nodes below max(new count,
    old count): a queue refilled after a search with many candidates (and after
    drops and appends) holds the same tree, to every entry, as a fresh queue
    filled with the same springs."""
    lat, solver, k, g = small
    rng = np.random.default_rng(8)
    nn, ms = lat.n_nodes, lat.n_springs
    den = lat.rest_length * lat.break_strain
    broken = rng.uniform(size=ms) < 0.05
    g_prev, dg = rng.normal(0, 1e-8, ms), rng.normal(0, 1e-6, ms)
    u_big, du = rng.normal(0, 1e-8, (nn, 2)), rng.normal(0, 1e-5, (nn, 2))
    cnt, slot, cand, cf, tree, rbuf = _queue(u_big, du, lat, solver, g_prev, dg, 0.1, den, broken)
    EK.drop_candidates(cand[:5].copy(), slot, cf, tree)
    assert cnt > 1000
    for margin in (0.5, 1e300, 0.2):  # fewer, more, fewer candidates than before
        u = rng.normal(0, 3e-6, (nn, 2))
        cnt = EK.ramp_candidates(u, du, lat.springs, solver.n, g_prev, dg, 0.3, den, broken, margin,
                                slot, cand, cf, tree, rbuf, cnt)
        fresh = _queue(u, du, lat, solver, g_prev, dg, 0.3, den, broken, margin)
        assert cnt == fresh[0] and 0 < cnt < (~broken).sum() or margin == 1e300
        assert np.array_equal(tree, fresh[4]) and np.array_equal(slot, fresh[1])
        assert np.array_equal(cand[:cnt], fresh[2][:cnt]) and np.array_equal(cf[:, :cnt], fresh[3][:, :cnt])


def test_lazy_ramp_state_matches_the_advanced_displacement(small):
    """The ramp advances the load without touching the displacement; the nodes a
    local update reads are brought to the new level (EK.advance_nodes), and
    EK.at_level gives the whole field: both equal u + (lam - lam_node) du."""
    lat, solver, k, g = small
    rng = np.random.default_rng(7)
    ptr, spr, nbr = EK.node_spring_index(lat.springs, lat.n_nodes)
    u = rng.normal(0, 1e-6, (lat.n_nodes, 2))
    du = rng.normal(0, 1e-6, (lat.n_nodes, 2))
    lam_n = rng.uniform(0, 0.3, lat.n_nodes)
    want = u + (0.6 - lam_n)[:, None] * du
    patch = EK.patch_nodes(np.array([5, 900], dtype=np.int64), ptr, nbr, 2,
                          np.zeros(lat.n_nodes, dtype=np.int64), 1)
    touched = np.unique(np.concatenate([patch, nbr[np.concatenate([np.arange(ptr[a], ptr[a + 1])
                                                                    for a in patch])]]))
    u2, lam2 = u.copy(), lam_n.copy()
    EK.advance_nodes(patch, ptr, nbr, u2, lam2, du, 0.6)
    assert np.all(lam2[touched] == 0.6) and np.array_equal(np.delete(lam2, touched), np.delete(lam_n, touched))
    np.testing.assert_allclose(u2[touched], want[touched], rtol=1e-12, atol=1e-20)
    np.testing.assert_allclose(EK.at_level(u2, lam2, du, 0.6), want, rtol=1e-12, atol=1e-20)


@pytest.mark.slow
def test_pruned_event_search_gives_the_full_search_result(monkeypatch):
    """Leaving out of the break-event search the springs that cannot reach their
    limit on the current ramp (EK.ramp_candidates, grown by EK.refresh_candidates
    around each local update) changes nothing: the same states, bit for bit, as searching
    every spring (a candidate margin that admits them all)."""
    spec = Spec(nodes=3000, sections=8, years=5, seed=3)
    lat = lattice_for(spec)
    sizes = []
    real = EK.ramp_candidates

    def counted(u_a, du, springs, *args):
        cnt = real(u_a, du, springs, *args)
        sizes.append(cnt / len(springs))
        return cnt

    monkeypatch.setattr(EK, "ramp_candidates", counted)
    pruned = woodgen.simulate(spec, lattice=lat)
    monkeypatch.setattr(EK, "ramp_candidates", real)
    full = woodgen.simulate(spec, lattice=lat, options=Options.of(candidate_margin=1e300))
    assert pruned.states[-1].broken.sum() > 50
    assert sizes and max(sizes) < 0.5  # the search was pruned
    for a, b in zip(pruned.states, full.states):
        assert np.array_equal(a.broken, b.broken) and np.array_equal(a.positions, b.positions)


# ------------------------------------------------------------- physics ----

def test_uniform_isotropic_shrink_is_stress_free():
    # uniform: no earlywood/latewood difference and no reaction wood (which
    # shrinks differently across the grain, woodgen.simulation.growth)
    spec = Spec(nodes=2000, sections=3, years=1, schedule="thesis", seed=4, reaction_wood=0.0,
                species_overrides={"shrinkage_radial": 0.05, "shrinkage_tangential": 0.05})
    res = woodgen.simulate(spec, options=Options.of(latewood_shrink=1.0))
    lat = res.lattice
    sp = spec.resolved_species()
    eps = 0.05 * (sp.fsp - spec.climate_emc[0]) / sp.fsp
    last = res.states[-1]
    assert last.broken.sum() == 0
    assert not last.cracks
    # energy ~ 0 compared with a disc strained by eps everywhere
    e_scale = 0.5 * float((lat.stiffness * (eps * lat.rest_length) ** 2).sum())
    assert last.energy < 1e-5 * e_scale   # solved to TOLERANCE, not exactly
    # the disc shrinks homothetically about the mean node position: u = -eps (x - xbar)
    c = lat.positions.mean(axis=0)
    u = last.positions - lat.positions
    # (to the solver's tolerance and weak grounding: 1e-3 of the shrink displacement)
    assert np.abs(u + eps * (lat.positions - c)).max() < 1e-3 * eps * lat.outer_radius


@pytest.fixture(scope="module")
def thesis_runs():
    """Uniform anisotropic shrink (T > R), the thesis schedule, seeds 1-6, clear wood
    (knots off: with them seeds 3 and 6 have a dead knot across the section half-way
    out, whose encased boundary opens widest; tests/test_knots.py covers knots)."""
    return [woodgen.simulate(Spec(nodes=3000, sections=6, years=5, schedule="thesis", seed=sd, knots="off"))
            for sd in range(1, 7)]


def test_anisotropic_shrink_cracks_radially_and_wider_outside(thesis_runs):
    """Radial checks, open at the bark and widest towards it, in every one of six
    realisations. (Not asked: that the broken springs outside 0.7 of the radius
    open wider on average than those inside 0.5, since the inner tips and heart
    checks of a 3,000-node lattice open too.)"""
    corr = []
    for res in thesis_runs:
        lat = res.lattice
        last = res.states[-1]
        assert last.broken.sum() > 20
        total = sum(c.total_length for c in last.cracks)
        radial = sum(c.total_length * c.radial_fraction for c in last.cracks)
        tangential = sum(c.total_length * c.tangential_fraction for c in last.cracks)
        # most of the broken length runs within 30 degrees of the rays
        assert radial > 0.5 * total, (radial, total)
        assert radial > 2.0 * tangential, (radial, tangential)
        # the widest opening is towards the bark
        b = np.flatnonzero(last.broken)
        rn = 0.5 * (lat.radius_norm[lat.springs[b, 0]] + lat.radius_norm[lat.springs[b, 1]])
        assert rn[np.argmax(last.opening[b])] > 0.6
        # checks open at the bark; the longest of them widens towards it
        surface = [c for c in last.cracks if c.reaches_surface]
        assert surface
        main = max(surface, key=lambda c: c.total_length)
        corr.append(np.corrcoef(np.hypot(*(main.polyline - lat.pith).T), main.width)[0, 1])
    # width correlates with radius along the main check, on average (not in
    # every realisation)
    assert np.mean(corr) > 0.1, corr


@pytest.fixture(scope="module")
def moist_run(default_run_3000):
    """Default preset (hinoki, moisture schedule), small lattice: 3,000 nodes x
    12 Sections, seed 1 (conftest's session run, shared with test_cracks)."""
    return default_run_3000


def _broken_density(lat, broken, zone):
    s = lat.springs[broken]
    mid_in = zone[s[:, 0]] & zone[s[:, 1]]
    return mid_in.sum() / lat.node_area[zone].sum()


@pytest.fixture(scope="module")
def moist_run_2():
    """moist_run with seed 2 (shared by moist_runs and the Section-count test)."""
    return woodgen.simulate(Spec(nodes=3000, sections=12, years=5, seed=2))


@pytest.fixture(scope="module")
def moist_runs(moist_run, moist_run_2):
    """Default preset (hinoki, moisture schedule: T > R shrinkage and a moisture
    gradient), 3,000 nodes x 12 Sections, seeds 1-6 (seeds 1 and 2 are the
    module's moist_run and moist_run_2: the same specs, simulated once)."""
    return [moist_run, moist_run_2] + [woodgen.simulate(Spec(nodes=3000, sections=12, years=5, seed=sd))
                                       for sd in range(3, 7)]


@pytest.mark.slow
def test_main_checks_widen_towards_the_bark(moist_runs):
    """The opening grows with radius: in at least five of six realisations of the
    default log the main check (the longest that reaches the bark) is wider in
    its outer half than in its inner half, its width rises with radius along it
    and its widest point is in its outer half; over the six, the outer half is on
    average over 1.5x as wide. One in six may differ: with the growth field's
    eccentric pith and seeded ring widths, a main check that meets a ring shake
    part-way in opens most at that junction (seed 5: 1.11x, its widest span at
    0.11-0.14 m of a 0.15 m radius besides the mouth). The broken springs' mean
    opening does not rise with radius: the bark side's many narrow process-zone
    and shallow checks outnumber the deep main checks."""
    ratios, rising, outer_peak = [], [], []
    for res in moist_runs:
        lat = res.lattice
        surface = [c for c in res.states[-1].cracks if c.reaches_surface]
        assert surface
        main = max(surface, key=lambda c: c.total_length)
        r = np.hypot(*(main.polyline - lat.pith).T)
        outer = r >= np.median(r)
        ratios.append(main.width[outer].mean() / main.width[~outer].mean())
        rising.append(np.corrcoef(r, main.width)[0, 1] > 0.3)
        outer_peak.append(bool(outer[np.argmax(main.width)]))
    ratios = np.array(ratios)
    assert (ratios > 1.3).sum() >= 5 and ratios.mean() > 1.5, ratios
    assert sum(rising) >= 5 and sum(outer_peak) >= 5, (rising, outer_peak)


def test_sapwood_cracks_more_than_heartwood(moist_run):
    lat = moist_run.lattice
    last = moist_run.states[-1]
    sap = _broken_density(lat, last.broken, ~lat.heartwood)
    heart = _broken_density(lat, last.broken, lat.heartwood)
    assert sap > 2 * heart, (sap, heart)


@pytest.fixture(scope="module")
def moist_run_debarked(debarked_run_3000):
    """moist_run debarked (``bark='off'``): the bare side's drying, which the bark
    slows (conftest's session run, shared with test_cracks)."""
    return debarked_run_3000


def _surface_first(res, gap_share):
    lat = res.lattice
    mean, amp = res.spec.climate_emc
    s1 = res.states[1]
    emc = emc_at(s1.time, mean, amp)
    assert s1.mc_surface - emc < gap_share * (s1.mc_core - emc)
    assert s1.mc_core > res.spec.resolved_species().fsp
    for st in res.states[1:]:
        if st.time <= 1.0:   # later, winter rewetting can make the bark side wetter
            assert st.mc_surface <= st.mc_core + 1e-9
    first = int(res.break_section[res.break_section > 0].min())
    b = np.flatnonzero(res.break_section == first)
    rn = 0.5 * (lat.radius_norm[lat.springs[b, 0]] + lat.radius_norm[lat.springs[b, 1]])
    assert np.median(rn) > 0.8
    return (s1.mc_surface - emc) / (s1.mc_core - emc)


def test_surface_dries_first_and_first_cracks_open_at_the_surface(moist_run_debarked):
    """Debarked: after the first Section the bare side is near the air's EMC (within a
    quarter of the core's gap), the core still green; the first checks at the surface."""
    assert moist_run_debarked.spec.resolved_bark() is None
    _surface_first(moist_run_debarked, 0.25)


def test_in_bark_the_surface_still_dries_first_but_slower(moist_run, moist_run_debarked):
    """The default log, in bark: the side still dries first and the first checks open
    at the surface, but after the first Section the side's moisture gap is a larger
    share of the core's than on the debarked log (the bark's resistance)."""
    assert moist_run.spec.resolved_bark() is not None
    share = _surface_first(moist_run, 1.0)
    s1 = moist_run_debarked.states[1]
    emc = emc_at(s1.time, *moist_run_debarked.spec.climate_emc)
    assert share > 1.2 * (s1.mc_surface - emc) / (s1.mc_core - emc)


def test_broken_never_decreases_and_residual_below_tolerance(moist_run):
    prev = np.zeros_like(moist_run.states[0].broken)
    for st in moist_run.states:
        assert np.all(st.broken >= prev)
        prev = st.broken
        assert st.residual <= moist_run.tolerance
        assert st.n_breaks == int(st.broken.sum() - (0 if st.index == 0 else
                                                         moist_run.states[st.index - 1].broken.sum()))
    bs = moist_run.break_section
    assert np.array_equal(bs >= 0, moist_run.states[-1].broken)


def test_checks_localise_into_a_few_main_cracks(moist_run):
    cracks = moist_run.states[-1].cracks
    total = sum(c.total_length for c in cracks)
    top = sorted((c.total_length for c in cracks), reverse=True)[:8]
    assert total > 0
    assert sum(top) > 0.5 * total, (sum(top), total, len(cracks))


def test_isotropic_shrinkage_with_moisture_gradient_still_checks_the_surface():
    spec = Spec(nodes=2000, sections=4, years=1, seed=3,
                species_overrides={"shrinkage_radial": 0.05, "shrinkage_tangential": 0.05})
    res = woodgen.simulate(spec, options=Options.of(latewood_shrink=1.0))
    lat = res.lattice
    last = res.states[-1]
    assert last.broken.sum() > 0
    b = np.flatnonzero(last.broken)
    rn = 0.5 * (lat.radius_norm[lat.springs[b, 0]] + lat.radius_norm[lat.springs[b, 1]])
    assert np.median(rn) > 0.75
    assert any(c.reaches_surface for c in last.cracks)


def test_same_seed_same_states_other_seed_other_pattern():
    """Same seed, same states to the bit, whether the drying runs in this process
    or in a second one (DryingSchedule); another seed, another pattern."""
    spec = Spec(nodes=2000, sections=3, years=2, seed=11)
    a = woodgen.simulate(spec, options=Options.of(moisture_process=False))
    b = woodgen.simulate(spec, options=Options.of(moisture_process=True))
    assert not a.solver_stats["moisture_process"] and b.solver_stats["moisture_process"]
    c = woodgen.simulate(spec.replace(seed=12))
    for sa, sb in zip(a.states, b.states):
        assert np.array_equal(sa.positions, sb.positions)
        assert np.array_equal(sa.broken, sb.broken)
        assert np.array_equal(sa.opening, sb.opening)
        assert sa.moisture.tobytes() == sb.moisture.tobytes()
        assert sa.n_solves == sb.n_solves and sa.n_tooth_steps == sb.n_tooth_steps
        assert [x.id for x in sa.cracks] == [x.id for x in sb.cracks]
    assert a.states[-1].broken.sum() > 0
    assert a.lattice.n_springs != c.lattice.n_springs or \
        not np.array_equal(a.states[-1].broken, c.states[-1].broken)


def test_batch_rule_matches_one_at_a_time():
    """The batch rule (break every spring within batch_q of the most overstressed at
    a fixed load) gives the crack statistics of breaking one at a time: means over
    three seeds (a single small brittle run varies by +-15 % between equivalent
    rules)."""
    def stats(res):
        last = res.states[-1]
        cr = last.cracks
        big = [c for c in cr if len(c.springs) >= 3]
        total = sum(c.total_length for c in cr)
        return np.array([last.broken.sum(), len(big),
                         sum(c.total_length * c.radial_fraction for c in cr) / max(total, 1e-12),
                         max((float(c.width.max()) for c in cr), default=0.0)])

    one, batch, work = [], [], [0, 0]
    for seed in (6, 7, 8):
        spec = Spec(nodes=2000, sections=3, years=5, schedule="thesis", seed=seed)
        lat = build_lattice(spec.resolved_species(), spec.diameter, spec.nodes, spec.seed)
        for out, w, q in ((one, 0, 1.0), (batch, 1, None)):
            res = woodgen.simulate(spec, lattice=lat, options=None if q is None else Options.of(batch_q=q))
            out.append(stats(res))
            work[w] += sum(s.n_solves for s in res.states) + res.solver_stats["local_updates"]
    (n1, big1, rad1, w1), (n2, big2, rad2, w2) = np.mean(one, axis=0), np.mean(batch, axis=0)
    assert n1 > 20
    assert abs(n1 - n2) <= 0.1 * n1
    assert abs(big1 - big2) <= max(2, 0.3 * big1)
    assert abs(rad1 - rad2) < 0.1
    assert w2 == pytest.approx(w1, rel=0.3)
    assert work[1] <= work[0]


def _run_stats(res):
    """A run's crack and solver figures, as an array: broken springs, crack length
    (m), top-8 share, radial share, solves, exact corrections, applications of the
    factor, the largest residual of a Section."""
    last = res.states[-1]
    cr = last.cracks
    total = sum(c.total_length for c in cr)
    tl = sorted((c.total_length for c in cr), reverse=True)
    st = res.solver_stats
    return np.array([last.broken.sum(), total, sum(tl[:8]) / max(total, 1e-12),
                     sum(c.total_length * c.radial_fraction for c in cr) / max(total, 1e-12),
                     sum(s.n_solves for s in res.states), st["corrections"], st["applications"],
                     max(s.residual for s in res.states[1:])])


@pytest.mark.slow
def test_projections_keep_the_crack_statistics(moist_runs):
    """The approximate corrections at the end load (Galerkin projections on the
    recycled directions, no factor solve) replace most exact corrections and
    leave the crack statistics as they were: means over four seeds, every
    Section in equilibrium, against ``recycle_vectors=0`` (every correction an
    exact one, plain CG). The default runs are moist_runs' seeds 1-4 (3,000
    nodes x 12 Sections, default options)."""
    exact = np.mean([_run_stats(woodgen.simulate(Spec(nodes=3000, sections=12, years=5, seed=sd),
                                                 options=Options.of(recycle_vectors=0)))
                     for sd in (1, 2, 3, 4)], axis=0)
    assert [r.spec for r in moist_runs[:4]] == [Spec(nodes=3000, sections=12, years=5, seed=sd)
                                                for sd in (1, 2, 3, 4)]
    proj = np.mean([_run_stats(r) for r in moist_runs[:4]], axis=0)
    assert exact[0] > 100 and exact[5] > 20
    assert proj[0] == pytest.approx(exact[0], rel=0.1)  # broken springs
    assert proj[1] == pytest.approx(exact[1], rel=0.1)  # crack length
    assert abs(proj[2] - exact[2]) < 0.05 and abs(proj[3] - exact[3]) < 0.05  # top-8, radial
    assert proj[4] <= 1.05 * exact[4]  # no more exact solves...
    assert proj[5] < 0.7 * exact[5]  # ...and fewer exact corrections
    assert exact[7] <= TOLERANCE and proj[7] <= TOLERANCE


def test_ring_shakes_need_weak_ring_boundaries():
    base = Spec(nodes=2000, sections=4, years=5, seed=8)
    sound = woodgen.simulate(base)
    weak = woodgen.simulate(base.replace(ring_boundary_strength=0.25))

    def shake_length(res):
        return sum(c.total_length for c in res.states[-1].cracks if c.kind == "ring_shake")

    def total_length(res):
        return sum(c.total_length for c in res.states[-1].cracks)

    assert shake_length(weak) > 3 * shake_length(sound)
    assert shake_length(weak) > 0.2 * total_length(weak)
    assert shake_length(sound) < 0.2 * total_length(sound)


def test_local_patch_kernels_match_twins_and_reduce_the_residual(small):
    import scipy.sparse as sps
    from scipy.sparse import csgraph

    lat, solver, k, g = small
    ptr, spr, nbr = EK.node_spring_index(lat.springs, lat.n_nodes)
    seeds = np.unique(lat.springs[[10, 500]].ravel()).astype(np.int64)
    mark = np.zeros(lat.n_nodes, dtype=np.int64)
    patch = EK.patch_nodes(seeds, ptr, nbr, 3, mark, 1)
    # the patch is exactly the nodes within 3 hops (checked against scipy's BFS)
    adj = sps.coo_matrix((np.ones(lat.n_springs), (lat.springs[:, 0], lat.springs[:, 1])),
                         shape=(lat.n_nodes, lat.n_nodes))
    dist = csgraph.shortest_path(adj, directed=False, unweighted=True, indices=seeds).min(axis=0)
    assert set(patch.tolist()) == set(np.flatnonzero(dist <= 3).tolist())
    u0 = np.zeros((lat.n_nodes, 2))
    u1, v1 = u0.copy(), np.full_like(u0, 1e-5)
    fn = np.random.default_rng(3).normal(0.0, 1e-3 * solver.f_typ, (lat.n_nodes, 2))  # nodal loads
    EK.relax_patch_pair(u1, v1, patch, ptr, spr, lat.springs, solver.n, k, 0.5 * g, g, 0.5, g, g, 0.0,
                       solver.reg, 2, fn, 0.5, -1.0)
    # each field as its own numpy twin's pass
    u2 = T.relax_patch_np(u0.copy(), patch, ptr, spr, lat.springs, solver.n, k, 0.5 * g, g, 0.5,
                          solver.reg, 2, fn, 0.5)
    v2 = T.relax_patch_np(np.full_like(u0, 1e-5), patch, ptr, spr, lat.springs, solver.n, k, g, g, 0.0,
                          solver.reg, 2, fn, -1.0)
    assert np.allclose(u1, u2, rtol=1e-10, atol=1e-18) and np.allclose(v1, v2, rtol=1e-10, atol=1e-18)
    assert not np.allclose(u1, v1)
    # the u field's load: springs at g, and half the nodal loads fn
    f0 = (SK.nodal_forces(u0, lat.springs, solver.n, k, g) + 0.5 * fn)[patch]
    f1 = (SK.nodal_forces(u1, lat.springs, solver.n, k, g) + 0.5 * fn)[patch] - solver.reg * u1[patch]
    assert np.linalg.norm(f1) < 0.5 * np.linalg.norm(f0)


def test_creep_factors_are_the_limit_of_many_backward_euler_steps():
    """The exponential factors are what backward Euler converges to when a Section
    is cut into many sub-steps: phi for the elongation the Section starts with,
    psi for an elongation added at a constant rate."""
    from woodgen.simulation.run import creep_factors

    a = np.array([0.0, 1e-9, 0.05, 0.5, 2.0, 6.0])
    psi, phi = creep_factors(a)
    n = 20000
    f = 1.0 / (1.0 + a / n)
    e0, e1 = np.ones_like(a), np.zeros_like(a)
    for _ in range(n):
        e0 = f * e0
        e1 = f * (e1 + 1.0 / n)
    # backward Euler's own error is about a^2 / 2n relative (9e-4 at a = 6)
    assert np.allclose(phi, e0, rtol=2e-3) and np.allclose(psi, e1, rtol=2e-3)
    # one backward-Euler step (1 / (1 + a)) relaxes an increment more, the start less
    one = 1.0 / (1.0 + a)
    assert np.all(psi[2:] > one[2:]) and np.all(phi[2:] < one[2:])


def test_creep_update_converges_at_second_order_in_the_section_length():
    """Without breaks (strength x 1000, tight tolerance) and without a seasonal
    cycle, the elastic energy at 12 common times converges with the number of
    Sections (one mechanical step each, the same moisture steps) at second
    order."""
    import dataclasses

    import woodgen.simulation.run as sim

    base = Spec(nodes=2000, years=5, seed=1, emc_amplitude=0.0)
    lat = lattice_for(base)
    lat = dataclasses.replace(lat, break_strain=lat.break_strain * 1e3)

    def energies(n):
        opt = sim.Options.of(mech_step_days=None, moisture_substep_days=5 * 365.25 / 96 + 1e-6, tolerance=5e-6)
        res = sim.simulate(base.replace(sections=n), lattice=lat, options=opt)
        assert not res.states[-1].broken.any()
        return np.array([res.states[i * n // 12].energy for i in range(1, 13)])

    ref = energies(96)
    err = {n: np.abs(energies(n) - ref).max() / ref.max() for n in (12, 24)}
    assert err[12] / err[24] > 3.0


def test_mechanical_steps_split_long_sections():
    from woodgen.simulation.run import mechanical_steps

    MECH_STEP_DAYS = Numerics().mech_step_days

    steps = mechanical_steps(5.0, 24, MECH_STEP_DAYS)
    assert len(steps) == 24 and all(len(st) == 3 for st in steps)
    t = np.array([ts[0] for st in steps for ts in st])
    assert np.allclose(np.diff(t), 5.0 / 72) and t[-1] == 5.0
    assert [st[-1][0] for st in steps] == [5.0 * s / 24 for s in range(1, 25)]
    assert all(ts[2] == 2 for st in steps for ts in st)  # 25-day steps, 2 moisture sub-steps
    assert [len(st) for st in mechanical_steps(5.0, 60, MECH_STEP_DAYS)] == [1] * 60
    assert [len(st) for st in mechanical_steps(5.0, 12, None)] == [1] * 12
    assert max(ts[0] - st[0][0] for st in mechanical_steps(5.0, 7, MECH_STEP_DAYS) for ts in st) < 1.0


def test_section_count_samples_the_output_without_changing_the_physics(moist_run_2):
    """12 Sections over 5 years are solved in the same 60 monthly steps as 60
    Sections: every fifth state of the 60-Section run is the 12-Section run's, to
    the bit, and so are its cracks. (Before the mechanical steps, 12 Sections solved 12
    states and cracked less.)"""
    base = Spec(nodes=3000, years=5, seed=2)
    coarse = moist_run_2
    assert coarse.spec == base.replace(sections=12)
    fine = woodgen.simulate(base.replace(sections=60))
    assert int(coarse.states[-1].broken.sum()) > 50
    assert coarse.states[1].n_steps == 5 and fine.states[1].n_steps == 1
    assert coarse.states[1].summary()["mechanical_steps"] == 5
    for i in range(1, 13):
        a, b = coarse.states[i], fine.states[5 * i]
        assert a.time == b.time
        assert np.array_equal(a.broken, b.broken) and np.array_equal(a.positions, b.positions)
        # the same cracks (ids and list order follow the Section a spring broke in)
        assert ({(c.kind, frozenset(c.springs.tolist())) for c in a.cracks}
                == {(c.kind, frozenset(c.springs.tolist())) for c in b.cracks})
    assert sum(s.n_breaks for s in coarse.states) == sum(s.n_breaks for s in fine.states)


def test_each_mechanical_step_ends_in_equilibrium_below_every_strength():
    """The run's steps one by one (Simulation.dry_and_creep, .equilibrium,
    .take_up_creep): after each step's equilibrium the nodal imbalance is within
    the tolerance and no intact spring is over its strength; the creep take-up
    keeps the stress, leaving ``k psi (ext - g)`` as the next step's elastic
    elongation; and the cracks open on the way."""
    import contextlib

    from woodgen.simulation.run import SectionTally, Simulation

    sim = Simulation(Spec(nodes=2000, sections=1, years=1, seed=3), options=Options.of(moisture_process=False))
    tally = SectionTally()
    with contextlib.ExitStack() as stack:
        sim.start(stack)
        assert len(sim.states) == 1 and len(sim.steps[0]) == 12  # monthly steps
        for _, frac, _ in sim.steps[0]:
            load = sim.dry_and_creep(frac)
            sim.equilibrium(1, load, tally)
            sp = sim.sp
            assert sim.solver.residual(sim.u, load.k_eff, load.g) <= sim.tolerance
            ext = sim.solver.extension(sim.u)
            intact = ~sp.broken
            assert ((ext - load.g) / load.den)[intact].max() < 1.0 + 1e-3
            sim.take_up_creep(load)
            np.testing.assert_allclose(sp.e_start[intact], (load.psi * (ext - load.g))[intact],
                                       rtol=1e-9, atol=1e-12 * np.abs(ext).max())
    assert tally.n_breaks > 0 and sp.broken.sum() == tally.n_breaks and (sp.k[sp.broken] == 0).all()


def test_timings_account_for_the_run(moist_run):
    """Where the wall time went: every part is measured (not negative), the parts
    and ``other`` add up to the run's total, which is simulate()'s own time; the
    factor's applications took time in proportion to their count, and the local
    updates ran once per event."""
    t = moist_run.timings
    st = moist_run.solver_stats
    parts = {k: v for k, v in t.items() if k != "total"}
    assert set(parts) == {"factor applications", "first analysis", "refactorisations", "global updates",
                          "set-up", "drying and creep", "local updates", "candidate searches", "records",
                          "other"}
    assert all(v >= 0.0 for v in parts.values())
    assert t["total"] == pytest.approx(moist_run.seconds, abs=2e-3)
    assert sum(parts.values()) == pytest.approx(t["total"], abs=0.02)
    # the run applied the factor and refactorised, and took time for both
    assert st["applications"] > 0 and t["factor applications"] > 0.0
    assert st["preconditioner_builds"] > 1 and t["refactorisations"] > 0.0 and t["first analysis"] > 0.0
    assert st["local_updates"] > 0 and t["local updates"] > 0.0
    # nothing measured is counted twice: the measured parts stay within the total
    assert sum(v for k, v in parts.items() if k != "other") <= t["total"] + 0.01
