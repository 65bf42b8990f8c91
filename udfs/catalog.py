"""The declared SQL functions: each UDF module adds its own here with :func:`udf`, and
:mod:`mocapdb.udfs.register` puts them all on a connection."""

from __future__ import annotations

from collections.abc import Callable

# (name, factory, parameter types, return type, extra create_function kwargs). Parameter
# types None: DuckDB gives every parameter of the (unannotated) function the type ANY, and
# the function checks its own arguments. A factory
# takes the connection and the loaders and returns the function to register, so that a UDF
# can keep state per connection (a cursor, a cache). UDF modules append here through `udf`.
DECLARED: list[tuple[str, Callable, list | None, str, dict]] = []
# DuckDB keeps a registered function in the catalog of the database *instance*, which every
# connection of this process to the same file shares, but it does not keep the Python
# callable alive: once the registering connection closes, calling it from another connection
# crashes the process. Holding them here for the life of the process prevents that.
KEEP_ALIVE: list[Callable] = []


def udf(name: str, params: list | None, returns: str, **kwargs):
    """Decorator on a factory ``f(con, loaders) -> function``: ``register_all`` puts the
    function it returns on every connection as the SQL function ``name``."""

    def wrap(factory):
        DECLARED.append((name, factory, params, returns, kwargs))
        return factory

    return wrap
