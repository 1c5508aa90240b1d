"""Virtual joint plane (Eqs 5-6, series form): the displacement-discontinuity law, statically."""

import numpy as np
import pytest

from dlsm_plugin.lattice.cubic import periodic_width
from dlsm_plugin.material import PAPER_ROCK
from dlsm_plugin.scene.parse import parse_scene
from dlsm_plugin.solver.build import build_region

from tests.support import column_scene, stiffness_matrix

M, G = PAPER_ROCK.p_modulus, PAPER_ROCK.G


def periodic_scene(n_cells, d, rotation, joints, shear="hybrid", shares="balanced"):
    """(the scene of a periodic column n_cells long on a lattice rotated ``rotation`` deg, its width);
    ``shares``: ``[solver] joint_shares``."""
    w, angle = periodic_width(rotation, d, max_cells=24)
    s = column_scene(length=n_cells * d, d=d, joints=joints, rotation=angle)
    s["lattice"]["shear"] = shear
    s["solver"] = {"joint_shares": shares}
    s["domain"]["box"] = [[0, 0, 0], [w, n_cells * d, d]]
    s["boundaries"] = {"xmin": "periodic", "xmax": "periodic", "zmin": "periodic", "zmax": "periodic"}
    del s["source"]
    return parse_scene(s), w


def periodic_column(n_cells, d, rotation, joints, shear="hybrid", shares="balanced"):
    s, w = periodic_scene(n_cells, d, rotation, joints, shear, shares)
    return build_region(s), w


def column_compliance(region, w, d, L, component):
    """Push the top layer (within d/2 of y = L) by 1 um along ``component``, hold the bottom layer;
    return delta / sigma (m/Pa) from the reaction."""
    K = stiffness_matrix(region)
    n = region.n_owned
    X = region.X[:n]
    top = np.flatnonzero(X[:, 1] > L - 0.5 * d)
    bottom = np.flatnonzero(X[:, 1] < 0.5 * d)
    own = np.arange(3 * n)
    fixed = np.zeros(3 * n, bool)
    fixed[3 * top[:, None] + np.arange(3)] = True
    fixed[3 * bottom[:, None] + np.arange(3)] = True
    up = np.zeros(3 * n)
    up[3 * top + component] = 1e-6
    Ko = K[np.ix_(own, own)]
    free = ~fixed
    u = up.copy()
    u[free] = np.linalg.solve(Ko[np.ix_(free, free)], -Ko[np.ix_(free, fixed)] @ up[fixed])
    sigma = (Ko @ u)[3 * top + component].sum() / (w * d)
    # the held layers are lattice planes: the loaded length is their distance
    length = X[top, 1].mean() - X[bottom, 1].mean()
    return 1e-6 / sigma, length


@pytest.mark.parametrize("shear", ["hybrid", "paper", "volumetric"])
@pytest.mark.parametrize("ratio", [1e-2, 1.0, 1e2, 1e4])
def test_normal_and_shear_compliance_add_in_series(ratio, shear):
    # kn_j = ratio * M / d: from a soft joint to one 10^4 times stiffer than the rock layer it replaces.
    # A joint must add exactly 1/kn_j to the column's compliance L/M; a bond law without the
    # replaced layer (kn_b = kn_j A / n_cut) would be d/M too stiff, 10 % of this 10-cell column.
    d, n_cells = 1e-3, 10
    kn = ratio * M / d
    ks = ratio * G / d
    joint = {"point": [0, 4.5 * d, 0], "normal": [0, 1, 0], "kn": kn, "ks": ks}
    region, w = periodic_column(n_cells, d, 0.0, [joint], shear)
    comp_n, L = column_compliance(region, w, d, n_cells * d, 1)
    comp_s, _ = column_compliance(region, w, d, n_cells * d, 0)
    # abs=0: compliances are ~1e-13 m/Pa, below pytest.approx's default absolute tolerance.
    # Normal: exact up to the float32 storage of bond stiffnesses (6e-8 relative).
    assert comp_n == pytest.approx(L / M + 1 / kn, rel=1e-6, abs=0)
    # Shear, paper's formulation: the particles beside the joint have one-sided strain fits, so their
    # multi-body shear springs carry a uniform shear slightly differently from the bulk; measured
    # extra compliance 0.155 d/G at every kn (1.4 % of the total at kn = G/d); bound 0.2 d/G. The
    # hybrid certifies those particles here (nu = 0.2987): the same. Volumetric: their shear is in
    # the springs alone (ks = 0) and the replaced layer's volumetric energy is not counted twice
    # (formulation.volumetric_fraction), so the law is exact: float32 again
    extra_s = (comp_s - L / G - 1 / ks) / (d / G)
    if shear != "volumetric":
        assert 0.0 <= extra_s < 0.2, extra_s
    else:
        assert comp_s == pytest.approx(L / G + 1 / ks, rel=1e-6, abs=0), extra_s


@pytest.mark.parametrize("rotation", [15.0, 30.0, 45.0])
@pytest.mark.parametrize("ratio", [0.01, 1.0])
def test_law_on_rotated_lattices(rotation, ratio):
    # The plane y = 7.3 d cuts bonds of many lengths l* on a rotated lattice. With the provisional
    # shares A w_b / sum(w_b) the particles next to the plane carried forces different from the rock
    # bonds they lost: +0.29 ... +0.52 d/M of compliance (as if the joint were half a layer thicker).
    # The per-particle shares (joints/shares.py, JS-1 ... JS-4) balance every particle with cut
    # bonds in the plane-wave state; what is left comes from the particles without cut bonds whose
    # force changed through their neighbours' strain fits, handed to their cut neighbours: measured
    # +0.035 ... +0.058 d/M (hybrid, kn = 0.01 and 1 M/d). Bound 0.08 d/M: that with margin; relative
    # to the joint 0.08 kn d / M, 0.2 % of the Table 1 joint at lr = 1/100 (kn d / M = 0.024).
    d, n_cells = 1e-3, 16
    kn = ratio * M / d
    joint = {"point": [0, 7.3 * d, 0], "normal": [0, 1, 0], "kn": kn, "ks": kn}
    region, w = periodic_column(n_cells, d, rotation, [joint])
    intact, _ = periodic_column(n_cells, d, rotation, [])
    comp_j, _ = column_compliance(region, w, d, n_cells * d, 1)
    comp_0, _ = column_compliance(intact, w, d, n_cells * d, 1)
    extra = (comp_j - comp_0 - 1 / kn) / (d / M)
    assert 0.0 <= extra < 0.08, extra
    assert region.share_balance.bonds > 0 and region.share_balance.scale_range[0] > 0.0


@pytest.mark.parametrize("rotation", [15.0, 45.0])
def test_area_shares_on_rotated_lattices(rotation):
    # The default [solver] joint_shares = "area" (no set-up cost): the provisional shares A w_b /
    # sum(w_b), whose particles beside the plane carry forces different from the rock bonds they
    # lost: measured +0.37 d/M at 15 deg, +0.50 at 45 deg (kn = M/d); bounds 0.2 ... 0.6 d/M so the
    # test fails if the default silently changes to the balanced shares (< 0.08, test above).
    d, n_cells = 1e-3, 16
    kn = M / d
    joint = {"point": [0, 7.3 * d, 0], "normal": [0, 1, 0], "kn": kn, "ks": kn}
    region, w = periodic_column(n_cells, d, rotation, [joint], shares="area")
    intact, _ = periodic_column(n_cells, d, rotation, [], shares="area")
    comp_j, _ = column_compliance(region, w, d, n_cells * d, 1)
    comp_0, _ = column_compliance(intact, w, d, n_cells * d, 1)
    extra = (comp_j - comp_0 - 1 / kn) / (d / M)
    assert 0.2 < extra < 0.6, extra
    assert getattr(region, "share_balance", None) is None


@pytest.mark.parametrize("balance", [False, True])
@pytest.mark.parametrize("rotation", [15.0, 30.0, 45.0])
def test_shear_law_on_rotated_lattices(rotation, balance, monkeypatch):
    # Shear across the same joint (ks = G/d), along x and z. By default the shear shares keep their
    # provisional values (shares.SHEAR: balancing them worsens the converted SV at oblique incidence);
    # balanced (SHEAR on), every cut particle is at 15 and 30 deg, while at 45 deg (a period of
    # sqrt(2) d: one particle with a single cut bond per layer) no positive shares do and the
    # provisional ones are kept (ShareBalance.notes). Measured extra compliance (d/G), provisional:
    # 15 deg +0.10 / +0.12, 30 deg -0.09 / -0.09, 45 deg -0.22; balanced: 30 deg +0.03 / +0.04, the
    # rest unchanged. The aligned lattice's +0.155 d/G of the one-sided strain fits (test above) is
    # not at the cut particles' balance, so shares cannot remove it; the bounds are the aligned one
    # on either side: |extra| < 0.25 d/G.
    from dlsm_plugin.joints import shares

    monkeypatch.setattr(shares, "SHEAR", balance)
    d, n_cells = 1e-3, 16
    ks = G / d
    joint = {"point": [0, 7.3 * d, 0], "normal": [0, 1, 0], "kn": M / d, "ks": ks}
    region, w = periodic_column(n_cells, d, rotation, [joint])
    intact, _ = periodic_column(n_cells, d, rotation, [])
    for component in (0, 2):
        comp_j, _ = column_compliance(region, w, d, n_cells * d, component)
        comp_0, _ = column_compliance(intact, w, d, n_cells * d, component)
        extra = (comp_j - comp_0 - 1 / ks) / (d / G)
        assert abs(extra) < 0.25, (component, extra)
    kept = any("s:" in note for note in region.share_balance.notes)
    assert kept == (balance and rotation == 45.0), region.share_balance.notes
    if not balance:  # the provisional shear shares: kn_b / ks_b is the rock's kn / ks ratio per bond
        from dlsm_plugin.joints.cut import cut_bonds

        s, _ = periodic_scene(n_cells, d, rotation, [joint])
        _, provisional = cut_bonds(region.lattice, s.joints, s.material, s.domain)
        np.testing.assert_array_equal(region.pairs.ks, provisional.ks)


def test_aligned_shares_unchanged():
    # On the aligned lattice every cut particle is already balanced (5 bonds of l* = d per d^2):
    # its residual (2e-7 of a share, the float32 storage of the rock bonds' constants) is below
    # shares.ROUNDOFF: the normal and shear shares stay those of cut_bonds to the bit.
    from dlsm_plugin.joints.cut import cut_bonds

    d = 1e-3
    joint = {"point": [0, 4.5 * d, 0], "normal": [0, 1, 0], "kn": M / d, "ks": G / d}
    region, _ = periodic_column(10, d, 0.0, [joint])
    s = parse_scene(column_scene(length=10 * d, d=d, joints=[joint]))
    _, provisional = cut_bonds(region.lattice, s.joints, s.material, s.domain)
    np.testing.assert_array_equal(region.pairs.kn, provisional.kn)
    np.testing.assert_array_equal(region.pairs.ks, provisional.ks)
    assert region.share_balance.bonds == 0 and not region.share_balance.notes


def test_summary_reports_how_the_joint_area_is_shared():
    # summary.json says which share rule ran ([solver] joint_shares) and, balanced, how many cut
    # bonds were solved for and kept (on this rotated periodic column every cut particle balances)
    from dlsm_plugin.solver.model import build_particle_model

    d = 1e-3
    joint = {"point": [0, 7.3 * d, 0], "normal": [0, 1, 0], "kn": M / d, "ks": G / d}
    for shares in ("area", "balanced"):
        scene, _ = periodic_scene(16, d, 30.0, [joint], shares=shares)
        out = build_particle_model(scene).summary(0.0, 0, {})
        assert out["joint_shares"] == shares
        if shares == "balanced":
            assert out["joint_shares_solved"] > 0 and out["joint_shares_kept"] == 0, out


def _derived_sub_region(made, region, band, rock):
    """(joints.shares' sub-region of ``band``, ``made`` by it, and the same sub-lattice's model as
    shares made it before it reused constants: its own formulation, every star certified, every
    one-sided term kept)."""
    r = made(region, band, rock)  # the sub-lattice, rows and held dofs
    full = type(region)(
        r.lattice, r.material_of, region.materials, rock_mask=r._rock_mask, shear=region.shear,
        defer_formulation=True, bond_law=region.law,
    )  # fmt: skip
    full.alpha, full.fixed = region.alpha, r.fixed.copy()
    full.update_formulation()
    idle = np.zeros(band.old.size, bool)
    idle[band.n_read : band.n_local] = True
    full.drop_rows(idle)
    full.n_owned = band.n_read
    return r, full


@pytest.mark.parametrize("sides", ["periodic", "roller"])
def test_share_sub_regions_are_the_sub_lattices_model(sides, monkeypatch):
    # balance_shares' rock sub-region takes the region's own constants and its intact one certifies
    # only the stars within FORCE_HOPS of the rows (joints/shares.py): the forces at the rows must be
    # those of the sub-lattice's own formulation to the bit (the same kernels on the same rows,
    # constants and order; further out they may differ: the particles beyond STRAIN_HOPS have no
    # rows, and those that read them see their stress, NaN without a fit, not needed). A lattice
    # rotated 30 deg: the cut particles' stars are certified one by one; roller sides hold dofs
    # (they certify stars beside them) and read only the entries near the plane (no images).
    from dlsm_plugin.joints import shares
    from dlsm_plugin.validation import cases

    data, info = cases.jointed_scene(400e9, lr=1 / 100, rotation_deg=30)
    data["solver"] = {"joint_shares": "balanced"}
    if sides == "roller":
        data["domain"]["box"][1][0] = 20 * info["d"]
        data["boundaries"].update({"xmin": "roller", "xmax": "roller"})
        for p in data["probes"]:
            p["point"][0] = 10 * info["d"]
    seen = []
    made = shares._sub_region

    def checked(region, band, rock):
        r, full = _derived_sub_region(made, region, band, rock)
        u = np.random.default_rng(len(seen)).standard_normal((band.old.size, 3)) * 1e-6
        f, g = np.zeros_like(u), np.zeros_like(u)
        r.internal_force(u.ravel(), f.ravel())
        full.internal_force(u.ravel(), g.ravel())
        assert np.all(np.isfinite(f[band.rows])) and band.rows.any()
        np.testing.assert_array_equal(f[band.rows], g[band.rows])
        seen.append(rock)
        return r

    monkeypatch.setattr(shares, "_sub_region", checked)
    region = build_region(parse_scene(data))
    assert sorted(seen) == [False, True] and region.share_balance.bonds > 0
