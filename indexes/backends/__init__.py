"""The back-ends behind :class:`indexes.base.CodewordIndex`, one module each (the registry,
:mod:`indexes.registry`, imports one only when it is asked for, with its library)."""
