"""The dolfinx FEM region of dlsm-plugin, one module per job:

    mesh        FEMMesh, box_mesh, mesh_from_gmsh, BOX_FACES: the meshes and their named faces
    boundaries  PlaneWaveSource, FaceTerms: the registered boundary kinds and sources on named faces
    probes      the probe and stress operators on the FE dofs
    region      FEMRegion: the Region of the one central-difference integrator
    output      FEMFieldWriter: the FE mesh's fields as a series of the one field writer
    column      run_fem_column, ColumnResult: the FEM-only plane-wave reference

Importing it imports dolfinx (after ``dolfinx_solver``, which must come first).
"""

from __future__ import annotations

import dolfinx_solver  # noqa: F401  (must be imported before dolfinx / petsc4py)

from .boundaries import PlaneWaveSource
from .column import ColumnResult, run_fem_column
from .mesh import BOX_FACES, FEMMesh, box_mesh, mesh_from_cells, mesh_from_gmsh
from .output import FEMFieldWriter
from .region import FEMRegion

__all__ = [
    "BOX_FACES",
    "ColumnResult",
    "FEMMesh",
    "FEMRegion",
    "FEMFieldWriter",
    "PlaneWaveSource",
    "box_mesh",
    "mesh_from_cells",
    "mesh_from_gmsh",
    "run_fem_column",
]
