"""The files a Chrono run leaves on disk, read into particles and tool poses (and their column layouts).

Particle frames (one file per output frame):

* ``gpu-csv``: Chrono::GPU / Chrono::DEM ``ChSystemGpu::WriteParticleFile`` CSV, header ``x,y,z`` then
  the optional groups ``,vx,vy,vz`` ``,absv`` ``,fixed`` ``,wx,wy,wz`` ``,fx,fy,fz`` in that order
  (default output ``x,y,z,absv``). All spheres share one radius, which is not in the file.
* ``gpu-hdf5``: the same output as HDF5, one file per frame with 1-D datasets ``x``, ``y``, ``z`` and
  the same optional ones.
* ``deme-csv``: DEM-Engine ``DEMSolver::WriteSphereFile`` CSV, header ``X,Y,Z,r`` then optional
  ``,absv`` ``,v_x,v_y,v_z`` ``,w_x,w_y,w_z``.
* ``deme-clump-csv``: DEM-Engine ``WriteClumpFile`` CSV, ``X,Y,Z,Qw,Qx,Qy,Qz,clump_type`` then
  optional columns; each clump's spheres come from its template's offsets (profile).

The tool (bucket): a legacy ASCII VTK ``UNSTRUCTURED_GRID`` or ``POLYDATA`` mesh per frame in the world
frame, or one body pose log written by ``utils::ChWriterCSV``: ``t, x, y, z, e0, e1, e2, e3``
(quaternion w, x, y, z), each value followed by the delimiter (so every line ends with one).

Chrono's GPU solvers keep positions in single precision, and the readers take every position and
radius as a float32 value. The writers (the simulator of :mod:`wam.datagen.pybullet` uses them)
produce the same layouts with float32 values written to 9 significant digits, which read back
bit-exactly, so one frame written in any of the formats reads back to the same numbers.

Every reader raises one :class:`~wam.errors.InputError` naming the file and the problem.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wam.errors import InputError

__all__ = [
    "DEME_CLUMP_REQUIRED",
    "DEME_SPHERE_OPTIONAL",
    "DEME_SPHERE_REQUIRED",
    "FORMATS",
    "GPU_OPTIONAL",
    "GPU_REQUIRED",
    "ParticleFrame",
    "check_header",
    "detect_format",
    "read_header",
    "read_particle_frame",
    "read_pose_log",
    "read_vtk_mesh",
    "write_particle_frame",
    "write_pose_log",
    "write_vtk_mesh",
]

FORMATS = ("gpu-csv", "gpu-hdf5", "deme-csv", "deme-clump-csv")
GPU_REQUIRED = ("x", "y", "z")
GPU_OPTIONAL = (("vx", "vy", "vz"), ("absv",), ("fixed",), ("wx", "wy", "wz"), ("fx", "fy", "fz"))
DEME_SPHERE_REQUIRED = ("X", "Y", "Z", "r")
DEME_SPHERE_OPTIONAL = (("absv",), ("v_x", "v_y", "v_z"), ("w_x", "w_y", "w_z"))
DEME_CLUMP_REQUIRED = ("X", "Y", "Z", "Qw", "Qx", "Qy", "Qz", "clump_type")
DEME_CLUMP_OPTIONAL = DEME_SPHERE_OPTIONAL
_LAYOUTS = {
    "gpu-csv": (GPU_REQUIRED, GPU_OPTIONAL),
    "gpu-hdf5": (GPU_REQUIRED, GPU_OPTIONAL),
    "deme-csv": (DEME_SPHERE_REQUIRED, DEME_SPHERE_OPTIONAL),
    "deme-clump-csv": (DEME_CLUMP_REQUIRED, DEME_CLUMP_OPTIONAL),
}


class ParticleFrame:
    """One frame's spheres: centres ``(P, 3)`` and radii ``(P,)`` (float32 values, as float64) in the
    file's units and axes."""

    __slots__ = ("centres", "radii")

    def __init__(self, centres: np.ndarray, radii: np.ndarray):
        self.centres = np.asarray(centres, np.float32).astype(np.float64)
        self.radii = np.asarray(radii, np.float32).astype(np.float64)


def read_header(path: Path) -> tuple[str, ...]:
    """The column names of a particle frame (CSV first line, or the HDF5 file's datasets in layout order)."""
    if path.suffix.lower() in (".h5", ".hdf5"):
        import h5py

        try:
            with h5py.File(path, "r") as f:
                names = [k for k in f if isinstance(f[k], h5py.Dataset)]
        except OSError as err:
            raise InputError(f"{path}: not a readable HDF5 file ({err})") from None
        order = [c for group in ((GPU_REQUIRED,), GPU_OPTIONAL) for cols in group for c in cols]
        return tuple(sorted(names, key=lambda c: order.index(c) if c in order else len(order)))
    try:
        with path.open() as f:
            line = f.readline()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read it ({err})") from None
    cols = tuple(c.strip() for c in line.strip().rstrip(",").split(","))
    if not line.strip() or not all(cols):
        raise InputError(f"{path}: empty or malformed header line {line.strip()!r}")
    return cols


def detect_format(path: Path, header: tuple[str, ...]) -> str:
    """The particle format of a file from its suffix and header; a clear error when none fits."""
    if path.suffix.lower() in (".h5", ".hdf5"):
        return "gpu-hdf5"
    first = header[:1]
    if first == ("x",):
        return "gpu-csv"
    if header[:4] == DEME_CLUMP_REQUIRED[:4]:
        return "deme-clump-csv"
    if first == ("X",):
        return "deme-csv"
    raise InputError(
        f"{path}: header {','.join(header)!r} is no Chrono particle output (expected x,y,z[,...] from "
        f"Chrono::GPU, X,Y,Z,r[,...] from DEM-Engine WriteSphereFile or X,Y,Z,Qw,Qx,Qy,Qz,clump_type[,...] "
        f"from WriteClumpFile)"
    )


def check_header(path: Path, header: tuple[str, ...], fmt: str) -> None:
    """Check ``header`` against the layout of ``fmt``: required columns first, known optional groups."""
    required, optional = _LAYOUTS[fmt]
    for k, name in enumerate(required):
        if k >= len(header) or header[k] != name:
            got = header[k] if k < len(header) else "nothing"
            raise InputError(
                f"{path}: missing column {name!r} of the {fmt} layout (column {k + 1} is {got!r}; "
                f"header {','.join(header)})"
            )
    known = {c for group in optional for c in group}
    rest = header[len(required):]
    for name in rest:
        if name not in known:
            raise InputError(
                f"{path}: unknown column {name!r} in a {fmt} header (known optional columns: "
                f"{', '.join(c for group in optional for c in group)})"
            )
    for group in optional:
        present = [c in rest for c in group]
        if any(present) and not all(present):
            missing = [c for c, p in zip(group, present, strict=True) if not p]
            raise InputError(f"{path}: column group {','.join(group)} is incomplete "
                             f"(missing {', '.join(missing)})")


def _read_csv(path: Path, header: tuple[str, ...]) -> np.ndarray:
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2, dtype=np.float64,
                          usecols=range(len(header)))
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: malformed CSV row ({err})") from None
    if data.size and data.shape[1] != len(header):
        raise InputError(f"{path}: rows have {data.shape[1]} values for {len(header)} columns")
    if not np.all(np.isfinite(data)):
        raise InputError(f"{path}: {int((~np.isfinite(data)).any(axis=1).sum())} rows hold NaN or inf")
    return data.reshape(-1, len(header))


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors ``v (..., 3)`` by unit quaternions ``q (..., 4)`` (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def read_particle_frame(path: Path, fmt: str, header: tuple[str, ...], *, radius: float | None,
                        clump_templates: dict[int, np.ndarray]) -> ParticleFrame:
    """Read one particle frame of a known format and checked header (file units, file axes)."""
    if fmt == "gpu-hdf5":
        import h5py

        try:
            with h5py.File(path, "r") as f:
                cols = [np.asarray(f[c][...], dtype=np.float64).reshape(-1) for c in GPU_REQUIRED]
        except (OSError, KeyError) as err:
            raise InputError(f"{path}: cannot read datasets x, y, z ({err})") from None
        if len({len(c) for c in cols}) != 1:
            raise InputError(f"{path}: datasets x, y, z differ in length")
        centres = np.stack(cols, axis=1)
        if not np.all(np.isfinite(centres)):
            raise InputError(f"{path}: positions hold NaN or inf")
        return ParticleFrame(centres, np.full(len(centres), float(radius)))
    data = _read_csv(path, header)
    if fmt == "gpu-csv":
        return ParticleFrame(data[:, :3], np.full(len(data), float(radius)))
    if fmt == "deme-csv":
        if np.any(data[:, 3] <= 0):
            raise InputError(f"{path}: sphere radii r must be positive")
        return ParticleFrame(data[:, :3], data[:, 3].copy())
    # Clumps: every template sphere at the clump's position plus its rotated offset.
    kinds = data[:, 7].astype(np.int64)
    missing = sorted(set(kinds.tolist()) - set(clump_templates))
    if missing:
        raise InputError(f"{path}: clump_type {missing[0]} has no template in the profile "
                         f"(particles.clump_templates)")
    q = data[:, 3:7] / np.linalg.norm(data[:, 3:7], axis=1, keepdims=True)
    centres, radii = [], []
    for kind in sorted(set(kinds.tolist())):
        sel = kinds == kind
        tmpl = clump_templates[kind]
        off = _quat_rotate(q[sel][:, None, :], tmpl[None, :, :3])
        centres.append((data[sel, None, :3] + off).reshape(-1, 3))
        radii.append(np.tile(tmpl[:, 3], int(sel.sum())))
    if not centres:
        return ParticleFrame(np.zeros((0, 3)), np.zeros(0))
    return ParticleFrame(np.concatenate(centres), np.concatenate(radii))


def read_vtk_mesh(path: Path) -> tuple[np.ndarray, int]:
    """Points ``(V, 3)`` and the cell count of a legacy ASCII VTK mesh (UNSTRUCTURED_GRID or POLYDATA)."""
    try:
        tokens = path.read_text().split()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read it ({err})") from None
    upper = [t.upper() for t in tokens]
    if "DATASET" not in upper:
        raise InputError(f"{path}: not a legacy VTK file (no DATASET line)")
    kind = upper[upper.index("DATASET") + 1]
    if kind not in ("UNSTRUCTURED_GRID", "POLYDATA"):
        raise InputError(f"{path}: VTK dataset {kind} is not a mesh (expected UNSTRUCTURED_GRID or POLYDATA)")
    if "POINTS" not in upper:
        raise InputError(f"{path}: VTK mesh has no POINTS")
    k = upper.index("POINTS")
    try:
        n = int(tokens[k + 1])
        pts = np.array(tokens[k + 3:k + 3 + 3 * n], dtype=np.float64).reshape(n, 3)
    except (ValueError, IndexError):
        raise InputError(f"{path}: malformed VTK POINTS block") from None
    cells = 0
    for key in ("CELLS", "POLYGONS", "TRIANGLE_STRIPS"):
        if key in upper:
            try:
                cells += int(tokens[upper.index(key) + 1])
            except (ValueError, IndexError):
                raise InputError(f"{path}: malformed VTK {key} line") from None
    if n == 0 or cells == 0:
        raise InputError(f"{path}: the tool mesh has {n} points and no cells")
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{path}: the tool mesh's points hold NaN or inf")
    return pts, cells


def read_pose_log(path: Path) -> np.ndarray:
    """A ``ChWriterCSV`` body pose log as ``(F, 8)``: t, x, y, z, e0, e1, e2, e3 (quaternion w, x, y, z)."""
    rows = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise InputError(f"{path}: cannot read it ({err})") from None
    for k, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        # ChWriterCSV writes the delimiter after every value, so each line ends with one.
        parts = [p.strip() for p in text.rstrip(",").split(",")]
        if len(parts) != 8:
            raise InputError(f"{path}: line {k} has {len(parts)} values, expected t,x,y,z,e0,e1,e2,e3")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            if not rows:  # a header line
                continue
            raise InputError(f"{path}: line {k} holds a value that is not a number") from None
    if not rows:
        raise InputError(f"{path}: the pose log holds no rows")
    out = np.array(rows)
    if not np.all(np.isfinite(out)):
        raise InputError(f"{path}: the pose log holds NaN or inf")
    norm = np.linalg.norm(out[:, 4:], axis=1)
    if np.any(np.abs(norm - 1.0) > 1e-3):
        k = int(np.flatnonzero(np.abs(norm - 1.0) > 1e-3)[0])
        raise InputError(f"{path}: row {k + 1}: quaternion e0..e3 is not unit length ({norm[k]:.4f})")
    out[:, 4:] /= norm[:, None]
    return out


def _f32(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float32)


def write_particle_frame(path: Path, fmt: str, centres: np.ndarray, radii: np.ndarray,
                         velocities: np.ndarray) -> None:
    """Write one frame in ``fmt`` (``gpu-csv``, ``gpu-hdf5`` or ``deme-csv``) with its default columns.

    ``gpu-*`` write ``x,y,z,absv`` (one radius for all, not written); ``deme-csv`` writes
    ``X,Y,Z,r,absv``. Positions and radii are float32 values [file units].
    """
    c, r = _f32(centres), _f32(radii)
    absv = _f32(np.linalg.norm(np.asarray(velocities, float), axis=1))
    if fmt == "gpu-hdf5":
        import h5py

        with h5py.File(path, "w") as f:
            for name, col in zip(("x", "y", "z", "absv"), (c[:, 0], c[:, 1], c[:, 2], absv), strict=True):
                f.create_dataset(name, data=col)
        return
    if fmt == "gpu-csv":
        header, table = "x,y,z,absv", np.column_stack([c, absv])
    elif fmt == "deme-csv":
        header, table = "X,Y,Z,r,absv", np.column_stack([c, r, absv])
    else:
        raise InputError(f"{path}: cannot write particle format {fmt!r} (gpu-csv, gpu-hdf5, deme-csv)")
    np.savetxt(path, table, fmt="%.9g", delimiter=",", header=header, comments="")


def write_vtk_mesh(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """A triangle mesh in the world frame as legacy ASCII VTK ``UNSTRUCTURED_GRID`` (like Chrono's)."""
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)
    lines = ["# vtk DataFile Version 2.0", "VTK from simulation", "ASCII", "DATASET UNSTRUCTURED_GRID",
             f"POINTS {len(v)} float"]
    lines += [f"{a:.9g} {b:.9g} {c:.9g}" for a, b, c in v]
    lines.append(f"CELLS {len(f)} {4 * len(f)}")
    lines += [f"3 {a} {b} {c}" for a, b, c in f]
    lines.append(f"CELL_TYPES {len(f)}")
    lines += ["5"] * len(f)
    path.write_text("\n".join(lines) + "\n")


def write_pose_log(path: Path, rows: np.ndarray) -> None:
    """A ``ChWriterCSV`` pose log: a ``t, x, y, z, e0, e1, e2, e3`` row per frame, a delimiter after each."""
    text = "".join("".join(f"{v:.9g}," for v in row) + "\n" for row in np.asarray(rows, float))
    path.write_text(text)
