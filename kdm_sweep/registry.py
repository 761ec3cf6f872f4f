"""A name -> class table for the variants of one interface (controller kinds, robot
models): the one place a sweep file's name string is turned into a class."""

from __future__ import annotations

from typing import Generic, TypeVar

T = TypeVar("T")

__all__ = ["Registry"]


class Registry(dict, Generic[T]):
    """Subclasses of ``base`` keyed by their class attribute ``attr``; ``path`` is the
    sweep-file key they are named by (for the error of :meth:`lookup`)."""

    def __init__(self, base: type, attr: str, path: str):
        super().__init__()
        self.base, self.attr, self.path = base, attr, path

    def register(self, cls: type[T]) -> type[T]:
        """Add ``cls`` under its name (usable as a class decorator); a later class of the
        same name replaces the earlier one."""
        if not (isinstance(cls, type) and issubclass(cls, self.base)) or not isinstance(getattr(cls, self.attr, None), str):
            raise TypeError(f"{cls!r} is not a {self.base.__name__} subclass with a '{self.attr}'")
        self[getattr(cls, self.attr)] = cls
        return cls

    def unregister(self, name: str) -> None:
        self.pop(name, None)

    def lookup(self, name, path: str | None = None) -> type[T]:
        """The class named ``name`` (``ConfigError`` naming ``path`` with a "did you mean")."""
        from .io.keys import choose

        return choose(name, path or self.path, self)
