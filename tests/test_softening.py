"""Cohesive softening springs (woodgen.simulation.softening): the sawtooth law, facets, and
the mesh objectivity it buys."""

import numpy as np
import pytest
from scipy.spatial import Delaunay

import woodgen
import twins.simulation as T
from woodgen.simulation import _sawtooth_kernels as SWK
from woodgen.simulation import softening as SW
from woodgen.simulation.lattice import lattice_for
from woodgen.spec import Spec


def _teeth_table(mu, teeth):
    """(teeth,) peak elongations and stiffness fractions of one spring's teeth."""
    i = np.arange(teeth)
    d, kappa = SW.tooth(np.full(teeth, mu), np.full(teeth, teeth), i)
    return d, kappa


def _path_work(d, kappa, teeth, steps=200_000):
    """Work to break one spring pulled monotonically (displacement control), by
    integrating its force along a fine elongation grid and applying the tooth rule
    (step to the next tooth when the force reaches the tooth's peak)."""
    stage = 0
    x = np.linspace(0.0, d[teeth - 1] * 1.0001, steps)
    dx = x[1] - x[0]
    w = 0.0
    for xi in x[1:]:
        while stage < teeth and xi >= d[stage]:
            stage += 1
        if stage == teeth:
            break
        w += kappa[stage] * (xi - 0.5 * dx) * dx
    return w, stage == teeth


@pytest.mark.parametrize("target", [0.8, 2.0, 4.35, 12.0, 40.0])
@pytest.mark.parametrize("n", [3, 8])
def test_sawtooth_dissipates_the_target_energy(target, n):
    mu, teeth = SW.sawtooth(np.array([target]), n)
    d, kappa = _teeth_table(mu[0], int(teeth[0]))
    w, broke = _path_work(d, kappa, int(teeth[0]))
    assert broke
    assert w == pytest.approx(target, rel=2e-3)


def test_sawtooth_teeth_lie_on_one_linear_softening_envelope():
    target = np.array([0.7, 3.0, 25.0])
    mu, teeth = SW.sawtooth(target, 6)
    assert list(teeth) == [6, 6, 17]  # max(6, ceil((2 t - 1) / 3))
    for j in range(3):
        d, kappa = _teeth_table(mu[j], int(teeth[j]))
        f = kappa * d  # peak force over the strength
        assert f[0] == 1.0 and d[0] == 1.0
        assert np.all(np.diff(d) > 0) and np.all(np.diff(f) < 0) and np.all(np.diff(kappa) < 0)
        slope = (f[1:] - 1.0) / (d[1:] - 1.0)
        assert np.allclose(slope, slope[0])
        assert np.isclose(1.0 - 1.0 / slope[0], mu[j])  # the envelope ends at mu
        # the sawtooth dissipates less than its envelope, so the envelope is stretched
        assert 2.0 * target[j] <= mu[j] < 2.0 * target[j] / 0.5


def test_teeth_are_spaced_in_elastic_elongations():
    """A longer envelope (a tougher spring, a finer lattice) gets more teeth, so the
    first tooth drops at a few elastic elongations at any resolution: a fixed
    number of teeth made the first one near-plastic on fine lattices."""
    target = np.array([4.0, 8.4, 17.7, 37.0, 500.0])  # 10k, 50k, 200k, 1M medians; a tail
    mu, teeth = SW.sawtooth(target)
    assert list(teeth) == [8, 8, 12, 25, SW.TEETH_MAX]
    d1, _ = SW.tooth(mu, teeth, np.ones(5, dtype=int))
    assert np.all(d1[:4] - 1.0 < 1.5 * SW.TOOTH_SPACING)


def test_brittle_where_the_lattice_is_already_tough_enough():
    mu, teeth = SW.sawtooth(np.array([0.3, 0.5, 0.9]), 5)
    assert list(teeth) == [1, 1, 5] and mu[0] == 1.0 and mu[2] > 1.8
    mu1, t1 = SW.sawtooth(np.array([3.0, 9.0]), 1)
    assert np.all(t1 == 1) and np.all(mu1 == 1.0)
    d, kappa = SW.tooth(mu1, t1, np.zeros(2, dtype=int))
    assert np.all(d == 1.0) and np.all(kappa == 1.0)


def test_sawtooth_kernels_match_their_numpy_twins_to_the_bit():
    """The numba tooth table, sawtooth work and envelope bisection give the same
    bits as their plain numpy twins (so the kernels did not change the results)."""
    rng = np.random.default_rng(3)
    target = 0.5 + rng.gamma(2.0, 20.0, 4000)
    mu, teeth = SW.sawtooth(target)
    assert teeth.min() == SW.TEETH and teeth.max() == SW.TEETH_MAX  # both limits met
    soft = teeth > 1
    mu_np = T.sawtooth_envelope_np(target[soft], teeth[soft], SW.BISECTION_STEPS)
    assert np.array_equal(mu[soft], mu_np)
    w = SWK.sawtooth_work(mu, teeth)
    assert np.array_equal(w, T.sawtooth_work_np(mu, teeth))
    np.testing.assert_allclose(w[soft], target[soft], rtol=1e-12)  # the bisection hit the target
    i = rng.integers(0, teeth)
    d, kappa = SW.tooth(mu, teeth, i)
    d_np, kappa_np = T.tooth_np(mu, teeth, i)
    assert np.array_equal(d, d_np) and np.array_equal(kappa, kappa_np)


def test_facets_of_an_equilateral_lattice_are_dual_edges():
    h = 0.01
    rows = []
    for j in range(12):
        for i in range(12):
            rows.append((i * h + (j % 2) * h / 2, j * h * np.sqrt(3) / 2))
    pos = np.array(rows)
    tri = Delaunay(pos).simplices.astype(np.int32)
    e = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1), axis=0)
    from woodgen.simulation.graph import spring_facets

    facet = spring_facets(pos, e.astype(np.int32), tri)
    length = np.hypot(*(pos[e[:, 1]] - pos[e[:, 0]]).T)
    # every triangle's area is shared by its three edges: sum of facet * L / 2 = area
    p = pos[tri]
    area = 0.5 * np.abs((p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
                        - (p[:, 2, 0] - p[:, 0, 0]) * (p[:, 1, 1] - p[:, 0, 1])).sum()
    assert (facet * length / 2).sum() == pytest.approx(area, rel=1e-12)
    unit = np.abs(length - h) < 1e-9 * h
    interior = unit & (facet > 0.75 * h / np.sqrt(3))
    assert interior.sum() > 200
    assert np.allclose(facet[interior], h / np.sqrt(3), rtol=1e-9)


def test_lattice_toughness_follows_the_species_and_the_ring_boundary():
    sound = lattice_for(Spec(nodes=3000))
    weak = lattice_for(Spec(nodes=3000, ring_boundary_strength=0.5))
    gf = woodgen.load_species("hinoki").fracture_energy
    assert 200.0 <= gf <= 300.0
    x = sound.crosses_ring
    np.testing.assert_allclose(weak.toughness[x], 0.25 * sound.toughness[x])
    np.testing.assert_array_equal(weak.toughness[~x], sound.toughness[~x])
    # the brittle lattice dissipates far less than the wood (this is why it softens)
    k, bs, L0 = sound.stiffness, sound.break_strain, sound.rest_length
    brittle = 0.5 * k * (bs * L0) ** 2 / sound.facet  # J/m^2 per spring
    assert np.median(brittle) < 0.2 * np.median(sound.toughness)


@pytest.mark.slow
def test_cohesive_crack_length_does_not_grow_with_resolution():
    """Brittle springs: a finer lattice is a more brittle wood, and cracks run
    further. Cohesive springs carry the same fracture energy at any spacing."""
    def length(nodes, fracture):
        res = woodgen.simulate(Spec(nodes=nodes, sections=12, seed=1, fracture=fracture))
        return sum(c.total_length for c in res.states[-1].cracks)

    coarse, fine = length(3000, "cohesive"), length(12000, "cohesive")
    assert coarse > 0.2 and fine > 0.2  # real checks in both
    assert 0.6 < fine / coarse < 1.5
    b_coarse, b_fine = length(3000, "brittle"), length(12000, "brittle")
    assert b_fine / b_coarse > 1.5
    assert b_fine > 2.0 * fine


def test_fracture_option_is_validated():
    with pytest.raises(woodgen.WoodgenError, match="fracture must be one of"):
        Spec(fracture="plastic")
    with pytest.raises(woodgen.SpecError, match="'fracture' has a bad value 3"):
        Spec.from_mapping({"fracture": 3})
    assert Spec.from_mapping({"fracture": "brittle"}).fracture == "brittle"
    assert Spec().resolved_fracture() == "cohesive"
    assert Spec(schedule="thesis").resolved_fracture() == "brittle"
    assert Spec(schedule="thesis", fracture="cohesive").resolved_fracture() == "cohesive"


def test_every_broken_spring_first_passed_all_its_teeth():
    spec = Spec(nodes=3000, sections=4, seed=2)
    res = woodgen.simulate(spec)
    lat = res.lattice
    _, teeth = SW.sawtooth(SW.work_target(lat))
    last = res.states[-1]
    steps = sum(s.n_tooth_steps for s in res.states)
    assert last.broken.sum() > 20 and last.n_softening > 0
    # each broken spring took (teeth - 1) tooth steps before it broke; springs
    # still softening took at least one
    assert steps >= int((teeth[last.broken] - 1).sum()) + last.n_softening
    rows = [s.summary() for s in res.states]
    assert rows[-1]["softening_springs"] == last.n_softening
    brittle = woodgen.simulate(spec.replace(fracture="brittle"))
    assert all(s.n_tooth_steps == 0 and s.n_softening == 0 for s in brittle.states)
    assert brittle.states[-1].broken.sum() > last.broken.sum()
