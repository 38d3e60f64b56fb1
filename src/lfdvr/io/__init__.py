"""File input and output: volume readers and light-field writers.

Readers need optional libraries per format (see :mod:`lfdvr.io.readers`); a missing one
raises ImportError naming the extra to install (``pip install lfdvr[nifti]`` etc.).
A file that cannot be read (truncated, corrupt, inconsistent) raises :class:`ReadError`,
a ``ValueError`` whose message names the file, the format and the problem. A file that
cannot be written raises :class:`WriteError`, an ``OSError`` naming the file and why;
every writer leaves either the complete file or what was there before.
"""

from .quilts import quilt_filename, quilt_layout
from .readers import (
    SUPPORTED,
    ReadError,
    detect_format,
    open_source,
    probe,
    read_sequence,
    read_volume,
    supported_formats,
)
from .writers import (
    WriteError,
    grid,
    quilt,
    read_quilt_metadata,
    to_uint8,
    write_exr,
    write_grid,
    write_npy,
    write_quilt,
    write_quilt_video,
    write_views,
)

__all__ = [
    "SUPPORTED",
    "ReadError",
    "WriteError",
    "detect_format",
    "grid",
    "open_source",
    "probe",
    "quilt",
    "quilt_filename",
    "quilt_layout",
    "read_quilt_metadata",
    "read_sequence",
    "read_volume",
    "supported_formats",
    "to_uint8",
    "write_exr",
    "write_grid",
    "write_npy",
    "write_quilt",
    "write_quilt_video",
    "write_views",
]
