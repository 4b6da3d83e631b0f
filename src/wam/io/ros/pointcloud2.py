"""sensor_msgs/PointCloud2 encode and decode with numpy, honouring the message's own layout.

Decoding reads each named field at its ``offset`` with its ``datatype`` and ``count``, steps points by
``point_step`` and rows by ``row_step`` (so per-point padding and per-row padding are skipped), and
honours ``is_bigendian``. Fields the caller does not ask for are ignored, whatever their type.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wam.errors import InputError
from wam.io.ros.bag import time_msg, typestore

__all__ = ["DATATYPES", "make_pointcloud2", "read_points", "structured_dtype"]

# sensor_msgs/PointField datatype codes -> numpy kinds (byte order added per message).
DATATYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_CODES = {np.dtype(v).str[1:]: k for k, v in DATATYPES.items()}


def structured_dtype(msg: Any, names: tuple[str, ...] | None = None, *, source: str = "") -> np.dtype:
    """The numpy structured dtype of one point of ``msg`` (``itemsize == point_step``).

    Only the fields in ``names`` (all fields when None) are included.

    Raises:
        InputError: A requested field is missing, has an unknown datatype, or lies past point_step.
    """
    order = ">" if msg.is_bigendian else "<"
    by_name = {f.name: f for f in msg.fields}
    wanted = tuple(by_name) if names is None else names
    missing = [n for n in wanted if n not in by_name]
    if missing:
        raise InputError(
            f"{source}PointCloud2 lacks field(s) {', '.join(missing)}; it has {', '.join(by_name) or 'none'}"
        )
    spec_names, formats, offsets = [], [], []
    for n in wanted:
        f = by_name[n]
        if f.datatype not in DATATYPES:
            raise InputError(f"{source}PointCloud2 field {n!r} has unknown datatype {f.datatype}")
        base = np.dtype(order + DATATYPES[f.datatype])
        count = max(int(f.count), 1)
        fmt = base if count == 1 else np.dtype((base, (count,)))
        if f.offset + fmt.itemsize > msg.point_step:
            raise InputError(
                f"{source}PointCloud2 field {n!r} (offset {f.offset}, {fmt.itemsize} bytes) lies past "
                f"point_step {msg.point_step}"
            )
        spec_names.append(n)
        formats.append(fmt)
        offsets.append(int(f.offset))
    return np.dtype(
        {"names": spec_names, "formats": formats, "offsets": offsets, "itemsize": int(msg.point_step)}
    )


def read_points(
    msg: Any,
    fields: tuple[str, ...] = ("x", "y", "z"),
    *,
    skip_nans: bool = True,
    source: str = "",
) -> np.ndarray:
    """The points of a PointCloud2 as a float64 array ``(N, len(fields))``, rows in cloud order.

    Args:
        msg: A sensor_msgs/msg/PointCloud2 (any object with its attributes).
        fields: Scalar fields to read, in this column order.
        skip_nans: Drop points where any requested field is not finite (organized clouds mark
            no-return beams with NaN).
        source: Prefix of error messages (the bag, topic and time).

    Raises:
        InputError: Missing fields, a layout that does not fit the data (truncated cloud), bad steps.
    """
    h, w, step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if h * w == 0:
        return np.zeros((0, len(fields)), dtype=np.float64)
    if step <= 0:
        raise InputError(f"{source}PointCloud2 point_step is {step}")
    if row_step < w * step:
        raise InputError(
            f"{source}PointCloud2 row_step {row_step} is less than width {w} x point_step {step}"
        )
    need = (h - 1) * row_step + w * step
    if data.size < need:
        raise InputError(
            f"{source}PointCloud2 is truncated: {data.size} bytes of data, its layout "
            f"({h} x {w}, point_step {step}, row_step {row_step}) needs {need}"
        )
    dtype = structured_dtype(msg, fields, source=source)
    # Rows may be padded past width * point_step: view each row's first w points only (a copy only
    # when there is row padding).
    rows = np.lib.stride_tricks.as_strided(data, shape=(h, w * step), strides=(row_step, 1), writeable=False)
    pts = np.ascontiguousarray(rows).reshape(-1).view(dtype)
    cols = [pts[name] for name in fields]
    for name, col in zip(fields, cols, strict=True):
        if col.ndim != 1:
            raise InputError(
                f"{source}PointCloud2 field {name!r} has count {col.shape[1]}, expected a scalar"
            )
    # Finite rows picked on the message's own columns, before the float64 copy (a column at a time:
    # a reduction over a short axis is several times slower).
    keep = None
    if skip_nans:
        for col in cols:
            if col.dtype.kind == "f":
                keep = np.isfinite(col) if keep is None else keep & np.isfinite(col)
    n = h * w if keep is None else int(np.count_nonzero(keep))
    out = np.empty((n, len(fields)), dtype=np.float64)
    for k, col in enumerate(cols):
        out[:, k] = col if keep is None else col[keep]
    return out


def make_pointcloud2(
    columns: dict[str, np.ndarray],
    *,
    frame_id: str,
    stamp_ns: int,
    height: int = 1,
    big_endian: bool = False,
    point_step: int | None = None,
    row_padding: int = 0,
    is_dense: bool | None = None,
):
    """Encode named 1-D columns (all of length ``height * width``) as a sensor_msgs/msg/PointCloud2.

    Fields are laid out in the given order, each at its natural size; ``point_step`` larger than the
    packed size pads every point (as many drivers do to 16- or 32-byte points), ``row_padding``
    appends bytes to every row. ``big_endian`` writes every field big-endian.
    """
    ts = typestore()
    PointField, PointCloud2, Header = (
        ts.types["sensor_msgs/msg/PointField"],
        ts.types["sensor_msgs/msg/PointCloud2"],
        ts.types["std_msgs/msg/Header"],
    )
    order = ">" if big_endian else "<"
    names = list(columns)
    n = len(next(iter(columns.values()))) if names else 0
    if height < 1 or n % height:
        raise ValueError(f"{n} points do not fill {height} rows")
    width = n // height
    fields, formats, offsets, off = [], [], [], 0
    for name in names:
        col = np.asarray(columns[name])
        if col.shape != (n,):
            raise ValueError(f"column {name!r} has shape {col.shape}, expected ({n},)")
        kind = col.dtype.str[1:]
        if kind not in _CODES:
            raise ValueError(f"column {name!r} has dtype {col.dtype}, not a PointField datatype")
        fields.append(PointField(name=name, offset=off, datatype=_CODES[kind], count=1))
        formats.append(np.dtype(order + kind))
        offsets.append(off)
        off += col.dtype.itemsize
    step = off if point_step is None else int(point_step)
    if step < off:
        raise ValueError(f"point_step {step} is smaller than the packed point size {off}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    pts = np.zeros(n, dtype=dtype)
    for name in names:
        pts[name] = columns[name]
    row_bytes = width * step
    row_step = row_bytes + int(row_padding)
    raw = pts.view(np.uint8).reshape(height, row_bytes)
    if row_padding:
        raw = np.concatenate([raw, np.zeros((height, row_padding), dtype=np.uint8)], axis=1)
    if is_dense is None:
        is_dense = bool(all(np.isfinite(np.asarray(columns[c], dtype=np.float64)).all() for c in names))
    return PointCloud2(
        header=Header(stamp=time_msg(stamp_ns), frame_id=frame_id),
        height=height,
        width=width,
        fields=fields,
        is_bigendian=big_endian,
        point_step=step,
        row_step=row_step,
        data=np.ascontiguousarray(raw).reshape(-1),
        is_dense=is_dense,
    )
