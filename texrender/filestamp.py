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


class RecentBuilds:
    """The last ``keep`` results of an expensive build, by a hashable key (least recently
    used first out). ``get(key, build)`` returns the kept result or builds, keeps and returns
    it; a key of None, or one that cannot be hashed (a duck-typed record), always builds.
    The results are shared: callers must treat them as read-only."""

    def __init__(self, keep: int):
        from collections import OrderedDict

        self.keep = keep
        self._items = OrderedDict()

    def get(self, key, build):
        try:
            hash(key)
        except TypeError:
            key = None
        if key is None:
            return build()
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        value = build()
        self._items[key] = value
        while len(self._items) > self.keep:
            self._items.popitem(last=False)
        return value
