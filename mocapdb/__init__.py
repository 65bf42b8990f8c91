"""mocapdb: motion-capture corpora as DuckDB tables.

``mocapdb.connect(path)`` opens a database and returns its :class:`~mocapdb.corpus.Corpus`.

``Corpus`` and ``connect`` are loaded on first use (PEP 562): they import DuckDB and pyarrow,
and the command line (:mod:`mocapdb.launch`) must be able to catch a Ctrl-C while those load,
which it cannot do while ``import mocapdb`` itself is still running.
"""

from mocapdb.errors import DatabaseLockedError, MocapdbError, ParseError

__all__ = ["Corpus", "connect", "MocapdbError", "ParseError", "DatabaseLockedError"]
__version__ = "0.1.0"
_LAZY = ("Corpus", "connect")


def __getattr__(name):
    if name in _LAZY:
        from mocapdb import corpus

        return getattr(corpus, name)
    raise AttributeError(f"module 'mocapdb' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY])
