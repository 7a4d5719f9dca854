"""The static model: topology, rest lengths, masses, tissues and loads, built in NumPy.

Nothing here changes while a simulation runs (parameters that a user tunes live in
:class:`taichi_diaphragm.config.Params`, the time-varying drive in
:class:`taichi_diaphragm.drivers.Control`). The Taichi solver uploads these arrays once.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import regions as R
from .coloring import colour_bound, colour_constraints
from .config import PRESSURES
from .mesh.bundle import BOTTOM, TOP, DiaphragmMesh, MeshError
from .mesh.geometry import vertex_areas, vertex_normals
from .text import plural


@dataclass(frozen=True)
class Model:
    """Arrays describing the diaphragm at rest (units: mm, kg).

    ``edges`` are the springs and distance constraints: every mesh edge plus the
    links between the sheets (thesis Algorithm 3). The per-vertex adjacency in CSR form
    (``adj_ptr``, ``adj_edge``, ``adj_other``) lets each vertex gather its edge terms in
    a fixed order, so that sums are deterministic without floating-point atomics.
    """

    rest_positions: np.ndarray   # (N, 3) float64, mm
    faces: np.ndarray            # (F, 3) int32
    sheet: np.ndarray            # (N,) int8
    region: np.ndarray           # (N,) int16
    edges: np.ndarray            # (E, 2) int32
    rest_length: np.ndarray      # (E,) float64, mm
    edge_tissue: np.ndarray      # (E,) int8, regions.TISSUE_*
    edge_is_link: np.ndarray     # (E,) bool
    wall_area_m2: np.ndarray     # (N,) float64: the vertex's share of the wall, A_i / 2 (m^2)
    vertex_tissue: np.ndarray    # (N,) int8, regions.TISSUE_*: which tissue's t and rho
    edge_geometry: np.ndarray    # (E,) float64: k_e / (E t), see TissueParams
    added_share: np.ndarray      # (N,) float64: 1 / (number of free vertices) if free, else 0
    free: np.ndarray             # (N,) bool: not an attachment (dynamic)
    support_area_m2: np.ndarray  # (N,) float64: the area (m^2, tapered) the abdomen bears on:
    #   'wall' half a loaded vertex's (top, and bottom linked to it), 'faces' a bottom one's
    #   whole, one sheet a top one's whole (build_model); else 0
    support_normal: np.ndarray   # (N, 3) float64: unit rest normal towards the abdomen there
    adj_ptr: np.ndarray          # (N+1,) int32
    adj_edge: np.ndarray         # (2E,) int32
    adj_other: np.ndarray        # (2E,) int32
    load_caudal: np.ndarray      # (N, 3) float64: load share x (0, 0, -1); shares sum to 1
    load_normal: np.ndarray      # (N, 3) float64: load share x rest normal towards the abdomen
    loaded_area_mm2: float
    thickness_mm: float          # the mesh's sheet spacing s (links: k = E t A_c / s^2)
    pressures: str = "wall"      # where the pressures act: PRESSURES, see build_model
    n_membrane_edges: int = -1   # edges [0, n) are the sheets', [n, E) the links (-1: E)
    columns: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), np.int32))
    """(C, 4) int32: a bottom vertex and the top triangle it links to (link_columns)"""
    column_volume: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """(C,) float64: each column's rest volume V0 > 0 (mm^3)"""
    column_tissue: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int8))
    """(C,) int8: the bottom vertex's tissue, regions.TISSUE_*"""
    link_colour_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))
    """(K + 1,) int32: the links of colour k are ``link_edges[ptr[k]:ptr[k + 1]]``
    (:func:`order_by_colour`)"""
    column_colour_ptr: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))
    """(K + 1,) int32: the columns of colour k are ``columns[ptr[k]:ptr[k + 1]]``"""

    @property
    def n_vertices(self) -> int:
        return len(self.rest_positions)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def kinematic(self) -> np.ndarray:
        return ~self.free

    @property
    def n_sheet_edges(self) -> int:
        """How many edges are the sheets': the first ones, before the links."""
        return self.n_edges if self.n_membrane_edges < 0 else self.n_membrane_edges

    @property
    def link_edges(self) -> np.ndarray:
        """Indices of the links between the sheets: the edges from ``n_sheet_edges`` on."""
        return np.arange(self.n_sheet_edges, self.n_edges)

    def masses(self, tissues, added_mass_kg: float):
        """Vertex masses m_i, inverse masses w_i and per-edge reduced masses (kg).

        m_i = rho t A_i / 2 of the vertex's tissue (``tissues``: a
        :class:`~taichi_diaphragm.config.TissuesParams`; each sheet carries half the wall)
        plus an equal share of ``added_mass_kg``, the abdominal contents that the
        diaphragm moves with it (equal rather than by area, so a small triangle does not
        make a light vertex that caps the stable time step). Attachment vertices get
        w_i = 0 (moved kinematically). The reduced mass of edge ij is 1 / (w_i + w_j),
        or the free end's mass if one end is kinematic.
        """
        rho_t = np.array([t.density * t.thickness * 1e-3 for t in (tissues.muscle,
                                                                   tissues.tendon)])
        mass = rho_t[self.vertex_tissue] * self.wall_area_m2 + added_mass_kg * self.added_share
        inv = np.where(self.free, 1.0 / mass, 0.0)
        wi, wj = inv[self.edges[:, 0]], inv[self.edges[:, 1]]
        mi, mj = mass[self.edges[:, 0]], mass[self.edges[:, 1]]
        edge_mass = np.where(wi + wj > 0, 1.0 / np.maximum(wi + wj, 1e-300), np.minimum(mi, mj))
        return mass, inv, edge_mass

    def attached_columns(self) -> tuple[np.ndarray, np.ndarray]:
        """``(ids, colour_ptr)``: the columns with one to three of their corners on an
        attachment, which the through-thickness sweep holds at the volume floor again
        after all the columns, :data:`ATTACHED_FLOOR_PASSES` times
        (:meth:`~taichi_diaphragm.through_thickness.ThroughThickness.sweep`).

        There the attachments' motion can press a column's free corners against it, and
        two such columns may need their shared corner on opposite sides, so the one
        pass of the columns leaves one of them inside out. They are listed by how many
        corners are attached, most first (so the columns with more free corners have
        the last word), each count colour by colour (:func:`order_by_colour`: no two of
        a colour share a vertex); ``colour_ptr`` (K + 1,) bounds the K colours in
        ``ids``. A column with all four corners attached cannot move and is left out."""
        attached = (~self.free[self.columns]).sum(axis=1) if len(self.columns) else \
            np.zeros(0, np.int64)
        ids, ptr = [np.zeros(0, np.int64)], [0]
        for count in ATTACHED_CORNERS:
            group = np.flatnonzero(attached == count)
            if len(group):
                order, colours = order_by_colour(self.columns[group], self.n_vertices)
                ids.append(group[order])
                ptr.extend(ptr[-1] + colours[1:])
        return np.concatenate(ids).astype(np.int32), np.asarray(ptr, np.int32)

    def attached_colour_bound(self) -> int:
        """The most colours :meth:`attached_columns` can have, whatever the regions: a
        :func:`~taichi_diaphragm.coloring.colour_bound` of all the columns for each
        count of attached corners."""
        return len(ATTACHED_CORNERS) * colour_bound(self.columns, self.n_vertices)

    def edge_stiffness(self, tissues, constraint: bool = False) -> np.ndarray:
        """k_e = E t g_e (N/m) of every edge; ``constraint``: with E_c, the XPBD modulus."""
        et = np.array([t.constraint_stiffness if constraint else t.membrane_stiffness
                       for t in (tissues.muscle, tissues.tendon)])
        return et[self.edge_tissue] * self.edge_geometry


def membrane_edge_geometry(vertices: np.ndarray, faces: np.ndarray, edges: np.ndarray,
                           rest: np.ndarray) -> np.ndarray:
    """g_e = sum_T A_T / L_e^2 over the triangles T beside each edge (Van Gelder 1998),
    so that k_e = E t g_e; 0 for an edge that borders no triangle."""
    tri = vertices[faces]
    face_area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                                     axis=1)
    n = len(vertices)
    key = edges[:, 0].astype(np.int64) * n + edges[:, 1]
    order = np.argsort(key)
    total = np.zeros(len(edges))
    for a, b in ((0, 1), (1, 2), (2, 0)):
        lo, hi = np.minimum(faces[:, a], faces[:, b]), np.maximum(faces[:, a], faces[:, b])
        fk = lo.astype(np.int64) * n + hi
        pos = order[np.searchsorted(key, fk, sorter=order)]
        np.add.at(total, pos, face_area)
    return total / rest ** 2


def build_adjacency(n: int, edges: np.ndarray):
    """CSR lists of incident edges per vertex, sorted by edge index (a fixed order)."""
    ends = np.concatenate([edges[:, 0], edges[:, 1]])
    other = np.concatenate([edges[:, 1], edges[:, 0]])
    eidx = np.concatenate([np.arange(len(edges)), np.arange(len(edges))])
    order = np.lexsort((eidx, ends))
    ptr = np.zeros(n + 1, np.int64)
    np.add.at(ptr, ends + 1, 1)
    ptr = np.cumsum(ptr)
    return ptr.astype(np.int32), eidx[order].astype(np.int32), other[order].astype(np.int32)


#: Van Gelder's g_e is capped at 4 times the equilateral value (sqrt 3 / 2): the short
#: edge of a sliver between large triangles would otherwise get a stiffness that caps dt
#: (the procedural 15k mesh has a 0.02 mm edge with g = 176, dt <= 1 ms); about 0.4% of
#: the edges of the 6k-25k meshes are capped.
MEMBRANE_GEOMETRY_CAP = 2.0 * np.sqrt(3.0)

LOAD_TAPER_MM = 30.0  #: the load fades in over this distance from the attachments


def load_taper(x: np.ndarray, kinematic: np.ndarray, width_mm: float = LOAD_TAPER_MM):
    """Weight in [0, 1] of the breath load: smoothstep of the distance to the nearest
    attachment vertex over ``width_mm``. Next to the ribs and the sternum the wall is
    held by the rib cage rather than pushed by the lungs, and a full load there would
    concentrate all the strain in the first row of edges by the rim."""
    from scipy.spatial import cKDTree

    if not kinematic.any():
        return np.ones(len(x))
    # only distances under width_mm matter: a bounded query stops there (inf beyond),
    # 24 s -> under 1 s on a 1M-vertex mesh
    d, _ = cKDTree(x[kinematic]).query(x, distance_upper_bound=width_mm)
    t = np.clip(d / width_mm, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


#: least shape quality 4 sqrt(3) A / sum L^2 (1: equilateral) of a column's top triangle.
#: The volume gradient of a column over a sliver moves the sliver's ends apart in its
#: plane rather than the bottom vertex along the normal: on the 2k mesh one 0.08 mm top
#: edge stretched 6-fold in a breath at dt 5 ms. 2% of the columns fall below.
COLUMN_MIN_QUALITY = 0.3
#: the least volume a link column keeps, as a fraction of its rest volume V0: a hard floor
#: under its compliant volume constraint (:func:`taichi_diaphragm.through_thickness.volume_floor_step`)
#: that stops a column turning inside out where a strong contraction folds the wall at
#: the ribs or stretches it at the sternum (see :meth:`Model.attached_columns`)
COLUMN_VOLUME_FLOOR = 0.2
#: how many times a sweep holds the attached columns at the floor after all the columns
#: (:meth:`Model.attached_columns`). Two columns that need their shared corner on
#: opposite sides meet only in a narrow wedge, which alternating projections approach
#: pass by pass: deep_spontaneous's worst column, when that preset turned the ribs three
#: times thesis Table 1's maxima, kept -0.11 V0 after one pass, 0.13 after two, 0.16
#: after three (default mesh, every 5 steps)
ATTACHED_FLOOR_PASSES = 2
#: the counts of attached corners that :meth:`Model.attached_columns` lists, in its order
ATTACHED_CORNERS = (3, 2, 1)


def order_by_colour(rows: np.ndarray, n_vertices: int):
    """``(order, ptr)``: the permutation that lists the constraints ``rows`` (vertex ids
    per row) colour by colour (:func:`~taichi_diaphragm.coloring.colour_constraints`,
    in row order within a colour), and the (K + 1,) offsets of the K colours in it.

    No two constraints of a colour share a vertex, so a serial Gauss-Seidel sweep in
    this order does for every constraint the arithmetic of projecting each colour at
    once, in parallel: the CPU's serial sweep and a GPU's loop per colour agree. Consecutive
    rows of a colour share no vertex either, so a CPU overlaps their arithmetic instead
    of waiting for each one's result."""
    c = colour_constraints(rows, n_vertices)
    return c.order.astype(np.int64), c.ptr.astype(np.int32)


def link_columns(x: np.ndarray, links: np.ndarray, sheet: np.ndarray, region: np.ndarray):
    """The through-thickness elements: one tetrahedron per bottom vertex linked to the
    three vertices of a top triangle (thesis Algorithm 3 links exactly so).

    Returns ``(columns, volume, tissue, colour_ptr)``: rows (bottom, t1, t2, t3), listed
    colour by colour (:func:`order_by_colour`), their vertices ordered so that the rest
    volume V0 = (t1 - b) . ((t2 - b) x (t3 - b)) / 6 is positive, V0 (mm^3), the bottom
    vertex's tissue, and the offsets of the colours. Bottom vertices with other than
    three links, and columns over a sliver (:data:`COLUMN_MIN_QUALITY`), get none.
    """
    empty = (np.zeros((0, 4), np.int32), np.zeros(0), np.zeros(0, np.int8),
             np.zeros(1, np.int32))
    if len(links) == 0:
        return empty
    links = np.asarray(links, np.int64)
    bottom_end = np.where(sheet[links[:, 0]] == BOTTOM, 0, 1)
    b = links[np.arange(len(links)), bottom_end]
    t = links[np.arange(len(links)), 1 - bottom_end]
    order = np.lexsort((t, b))
    b, t = b[order], t[order]
    ids, start, count = np.unique(b, return_index=True, return_counts=True)
    keep = count == 3
    if not keep.any():
        return empty
    s = start[keep]
    col = np.column_stack([ids[keep], t[s], t[s + 1], t[s + 2]])
    p0 = x[col[:, 0]]
    vol = np.einsum("ij,ij->i", x[col[:, 1]] - p0,
                    np.cross(x[col[:, 2]] - p0, x[col[:, 3]] - p0)) / 6.0
    flip = vol < 0
    col[flip, 2], col[flip, 3] = col[flip, 3].copy(), col[flip, 2].copy()
    vol = np.abs(vol)
    tri = x[col[:, 1:]]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    side2 = sum(np.sum((tri[:, a] - tri[:, b]) ** 2, axis=1) for a, b in ((0, 1), (1, 2), (2, 0)))
    ok = (4.0 * np.sqrt(3.0) * area >= COLUMN_MIN_QUALITY * side2) & (vol > 1e-6 * vol.max())
    tissue = np.where(region[col[:, 0]] == R.CENTRAL_TENDON, R.TISSUE_TENDON, R.TISSUE_MUSCLE)
    col, vol, tissue = col[ok], vol[ok], tissue[ok]
    order, ptr = order_by_colour(col, len(x))
    return col[order].astype(np.int32), vol[order], tissue[order].astype(np.int8), ptr


def build_model(mesh: DiaphragmMesh, pressures: str = "wall") -> Model:
    """Assemble the static model from a mesh bundle (masses: see :meth:`Model.masses`).

    ``pressures`` (:data:`PRESSURES`): ``"wall"`` puts the pleural load and the abdominal
    support on the wall as a whole, half on each sheet, as for a thin wall that is rigid
    through its thickness; ``"faces"`` puts the pleural load on the superior (top) sheet
    and the abdominal support on the inferior (bottom) sheet, each by its own sheet's
    area-weighted normals, and the wall carries them through its thickness with the
    links and the volumes of :func:`link_columns` (``solver.through_thickness``).
    """
    if pressures not in PRESSURES:
        raise ValueError(f"pressures must be one of {', '.join(PRESSURES)}, not {pressures!r}")
    x = mesh.vertices
    n = len(x)
    thickness = float(mesh.meta.get("thickness_mm", 3.0))
    mesh_edges = mesh.edges()
    if len(mesh.links):
        link = np.sort(mesh.links, axis=1)
        link = np.unique(link[link[:, 0] != link[:, 1]], axis=0)
        all_edges = np.concatenate([mesh_edges, link])
        is_link = np.concatenate([np.zeros(len(mesh_edges), bool), np.ones(len(link), bool)])
        all_edges, first = np.unique(all_edges, axis=0, return_index=True)
        is_link = is_link[first]
    else:
        all_edges, is_link = mesh_edges, np.zeros(len(mesh_edges), bool)
    links_last = np.argsort(is_link, kind="stable")  # the sheets' edges, then the links
    all_edges, is_link = all_edges[links_last], is_link[links_last]
    # the links colour by colour, for the through-thickness sweep
    link_order, link_colour_ptr = order_by_colour(all_edges[is_link], n)
    all_edges[is_link] = all_edges[is_link][link_order]
    rest = np.linalg.norm(x[all_edges[:, 0]] - x[all_edges[:, 1]], axis=1)
    if np.any(rest <= 1e-9):
        bad = np.flatnonzero(rest <= 1e-9)
        pairs = ", ".join(f"{a}-{b}" for a, b in all_edges[bad[:3]])
        raise MeshError(f"mesh {getattr(mesh, 'name', '')!r} has "
                        f"{plural(len(bad), 'zero-length edge')} (duplicate vertices: {pairs}{' ...' if len(bad) > 3 else ''}"
                        f" at {x[all_edges[bad[0], 0]].round(3).tolist()} mm); merge "
                        "duplicate vertices before simulating (taichi-diaphragm mesh prepare "
                        "merges them)")

    faces = np.asarray(mesh.faces, np.int64)
    area, normal = vertex_areas(x, faces), vertex_normals(x, faces)
    if np.any(area <= 0):
        raise MeshError(f"{int(np.sum(area <= 0))} vertices belong to no face; "
                        "remove unreferenced vertices")
    kinematic = R.is_attachment(mesh.region)
    if kinematic.all():
        raise MeshError("every vertex is an attachment: nothing is left free to move")

    tendon = mesh.region == R.CENTRAL_TENDON
    tissue = np.where(tendon[all_edges[:, 0]] & tendon[all_edges[:, 1]],
                      R.TISSUE_TENDON, R.TISSUE_MUSCLE).astype(np.int8)
    geometry = np.minimum(membrane_edge_geometry(x, mesh.faces, all_edges, rest),
                          MEMBRANE_GEOMETRY_CAP)
    if is_link.any():
        # a link is a column of the wall: its bottom vertex's area over its links
        link_end = np.where(mesh.sheet[all_edges[is_link, 0]] == BOTTOM,
                            all_edges[is_link, 0], all_edges[is_link, 1])
        per_vertex = np.bincount(link_end, minlength=n)
        geometry[is_link] = area[link_end] / per_vertex[link_end] / thickness ** 2

    # "wall": the pressure across the thin wall acts on the wall as a whole, half its
    # resultant on the loaded top vertices, half on the bottom vertices linked to
    # them, each half spread by area, and always towards the abdomen (the top sheet's
    # inward normal is the bottom sheet's outward one). "faces": all of it on the top.
    loaded_top = mesh.loaded & (mesh.sheet == TOP) & ~kinematic
    if not loaded_top.any():
        raise MeshError("no loaded top-sheet vertices: the breath load has nowhere to act. "
                        "The bundle's 'loaded' marks no free vertex of the superior sheet "
                        "('sheet' 0): prepare the mesh again with `taichi-diaphragm mesh "
                        "prepare` (with --lungs FILE the area under the lungs is loaded), "
                        "or set 'loaded' on the superior sheet's free vertices")
    loaded_bottom = np.zeros(n, bool)
    if len(mesh.links):
        lk = mesh.links[loaded_top[mesh.links[:, 1]]]
        loaded_bottom[lk[:, 0]] = True
    loaded_bottom &= (mesh.sheet == BOTTOM) & ~kinematic
    taper = load_taper(x, kinematic)
    a_top = np.where(loaded_top, area * taper, 0.0)
    a_bot = np.where(loaded_bottom, area * taper, 0.0)
    two_sheets = a_bot.sum() > 0
    if pressures == "faces" and not two_sheets:
        raise MeshError("solver.pressures: faces needs a two-sheet mesh whose bottom sheet "
                        "is linked under the loaded area; this mesh has none: use "
                        "solver.pressures: wall")
    if two_sheets and pressures == "wall":
        share = 0.5 * a_top / a_top.sum() + 0.5 * a_bot / a_bot.sum()
    else:
        share = a_top / a_top.sum()
    towards_abdomen = np.where((mesh.sheet == TOP)[:, None], -normal, normal)
    load_caudal = share[:, None] * np.array([0.0, 0.0, -1.0])
    load_normal = share[:, None] * towards_abdomen
    # The abdomen bears on the wall under the loaded area ("wall": like the load, half
    # on each sheet; "faces": on the bottom sheet). The reaction follows the
    # displacement (solver, metrics.abdominal_pressure).
    if not two_sheets:
        support_area = a_top
    elif pressures == "wall":
        support_area = 0.5 * (a_top + a_bot)
    else:
        support_area = a_bot
    ptr, adj_e, adj_o = build_adjacency(n, all_edges)
    columns, column_volume, column_tissue, column_colour_ptr = link_columns(
        x, mesh.links, mesh.sheet, mesh.region)
    return Model(
        rest_positions=x.copy(), faces=mesh.faces.copy(), sheet=mesh.sheet.copy(),
        region=mesh.region.copy(), edges=all_edges.astype(np.int32), rest_length=rest,
        edge_tissue=tissue, edge_is_link=is_link, wall_area_m2=0.5e-6 * area,
        vertex_tissue=np.where(tendon, R.TISSUE_TENDON, R.TISSUE_MUSCLE).astype(np.int8),
        edge_geometry=geometry, added_share=(~kinematic) / float((~kinematic).sum()),
        free=~kinematic, support_area_m2=1e-6 * support_area,
        support_normal=np.where((support_area > 0)[:, None], towards_abdomen, 0.0),
        adj_ptr=ptr, adj_edge=adj_e, adj_other=adj_o,
        load_caudal=load_caudal, load_normal=load_normal,
        loaded_area_mm2=float(a_top.sum()), thickness_mm=thickness, pressures=pressures,
        n_membrane_edges=int((~is_link).sum()), columns=columns,
        column_volume=column_volume, column_tissue=column_tissue,
        link_colour_ptr=link_colour_ptr, column_colour_ptr=column_colour_ptr,
    )


__all__ = ["Model", "build_model", "link_columns", "order_by_colour", "PRESSURES", "model_from_springs", "build_adjacency", "TOP", "BOTTOM"]


def model_from_springs(x: np.ndarray, edges: np.ndarray, mass: np.ndarray,
                       kinematic: np.ndarray, tissue: np.ndarray | None = None) -> Model:
    """A bare spring network (no faces, no load, no abdomen): for analytic test cases.

    Masses are given directly (kg) and every edge has g_e = 1: with a tissue
    ``density = 1000`` and ``thickness = 1`` (mm) and ``abdomen.added_mass = 0``,
    :meth:`Model.masses` returns ``mass`` and a spring's k is the ``modulus`` (kPa) in N/m.
    Kinematic vertices get region lumbar.
    """
    x = np.asarray(x, float).reshape(-1, 3)
    n = len(x)
    edges = np.asarray(edges, np.int32).reshape(-1, 2)
    kinematic = np.asarray(kinematic, bool)
    rest = np.linalg.norm(x[edges[:, 0]] - x[edges[:, 1]], axis=1)
    ptr, adj_e, adj_o = build_adjacency(n, edges)
    zeros3 = np.zeros((n, 3))
    return Model(
        rest_positions=x.copy(), faces=np.zeros((0, 3), np.int32), sheet=np.zeros(n, np.int8),
        region=np.where(kinematic, R.LUMBAR, R.MUSCLE).astype(np.int16), edges=edges,
        rest_length=rest,
        edge_tissue=(np.zeros(len(edges), np.int8) if tissue is None
                     else np.asarray(tissue, np.int8)),
        edge_is_link=np.zeros(len(edges), bool), wall_area_m2=np.asarray(mass, float),
        vertex_tissue=np.zeros(n, np.int8), edge_geometry=np.ones(len(edges)),
        added_share=np.zeros(n), free=~kinematic, support_area_m2=np.zeros(n),
        support_normal=zeros3.copy(),
        adj_ptr=ptr, adj_edge=adj_e, adj_other=adj_o, load_caudal=zeros3,
        load_normal=zeros3.copy(), loaded_area_mm2=1.0, thickness_mm=0.0)
