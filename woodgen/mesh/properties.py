"""The vertex property rows that carry the mesh's attributes through manifold3d.

Every input vertex of the log prism (:mod:`.solid`) and of the crack cutters
(:mod:`.crack_volumes`) is one row of ``_NPROP`` numbers: its position x, y, z in
the (u, v, x) frame (section coordinates, then the axial position), then the
channels below: surface label, crack id, raw UV, crack centre point and wall
offset, wall side. manifold3d interpolates them onto the vertices its booleans
create; :func:`.solid._split_vertices` reads them back.
"""

# manifold3d vertex property channels after x, y, z (in the (u, v, x) frame)
_P_LABEL, _P_CRACK, _P_U, _P_V, _P_CX, _P_CY, _P_DX, _P_DY, _P_SIDE = range(9)
_NPROP = 3 + 9
