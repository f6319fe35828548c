"""What identifies a file's content for in-process caches: size, mtime and a content hash."""

from __future__ import annotations

import hashlib
import os


def file_stamp(path) -> tuple | None:
    """(size, mtime, content hash) of a file, or None if it cannot be read, so that a cache
    keyed by it reads an edited file again. The hash: a file rewritten within one clock tick
    keeps its mtime (and often its size); hashing costs ~1 ms per MB, far less than decoding
    an image or parsing a mesh."""
    if path is None:
        return None
    try:
        st = os.stat(path)
        with open(path, "rb") as f:
            digest = hashlib.blake2b(f.read(), digest_size=16).hexdigest()
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns, digest
