"""Run under ``mpiexec -n N``: the joint pair bonds' shares of a scene built on N ranks.

    mpiexec -n 2 python tests/parallel/mpi_shares.py SCENE.toml OUT.npz

Writes OUT.npz on rank 0: for every entry of a joint pair bond that a rank owns (its ``i`` end in
the rank's slab), the grid indices of both ends (``gi``, ``gj``), ``kn`` and ``ks`` after
:func:`dlsm_plugin.joints.shares.balance_shares`, and ``scale``, kn over its provisional value
(``balance_shares`` run again on a copy would not show it: the build keeps no provisional kn).
"""

from __future__ import annotations

import sys

import numpy as np

import dlsm_plugin.solver.build as build
from dlsm_plugin.ranks import world
from dlsm_plugin.scene.parse import load_scene


def main(argv: list[str]) -> None:
    scene = load_scene(argv[0])
    ranks = world()
    seen = {}
    balance = build.balance_shares

    def balance_and_keep(region, joints, r, box=None):  # the shares as solved, before the region is distributed
        kn0 = region.pairs.kn.copy()
        report = balance(region, joints, r, box=box)
        p, lat = region.pairs, region.lattice
        own = p.i < lat.n_core
        gi = lat.grid_index
        seen["shares"] = (gi[p.i[own]], gi[p.j[own]], p.kn[own], p.ks[own], p.kn[own] / kn0[own])
        return report

    build.balance_shares = balance_and_keep
    build.build_particles(scene, build.scene_geometry(scene), ranks=ranks)
    parts = ranks.gather(seen["shares"])
    if ranks.root:
        gi, gj, kn, ks, scale = (np.concatenate([p[k] for p in parts]) for k in range(5))
        np.savez(argv[1], gi=gi, gj=gj, kn=kn, ks=ks, scale=scale)


if __name__ == "__main__":
    main(sys.argv[1:])
