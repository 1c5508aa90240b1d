"""The particle model spread over MPI ranks (``mpiexec -n N dlsm run SCENE``).

:mod:`.partition` cuts the lattice into slabs of lattice planes, one per rank; each rank builds its
slab and a margin around it (never the whole model); :mod:`.halo` fills the margin's
displacements from the ranks that own them every step, through dolfinx's ``IndexMap`` and its
scatterer. docs/parallel.md says how and why.
"""
