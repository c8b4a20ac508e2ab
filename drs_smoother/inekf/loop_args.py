"""The event loop's arguments that outlive one call, held in one compiled object (numba's StructRef).

The loop (engine.py) reads the filter's d and P, its state, its registers, the kinds' streams and the
outputs it writes: 75 arrays in groups (registers.py). numba unboxes each array passed from Python
with a new MemInfo (about 5 us per call for all of them), which the streaming filter paid at every
state query; one LoopArgs is unboxed in about 0.1 us. The caller makes a LoopArgs again whenever one
of its arrays is replaced (a history's buffer grows, another outputs object, new d and P after a contact
change); the loop stores its d and P in it and returns whether it replaced them (the caller then reads them:
`d_and_P`), so that a LoopArgs always holds the state's. Interpreted
(numba_cache.interpreted): a plain Python object with the same fields. The compiled one has no Python
attributes: `fields()` reads them.

A Bundle is the same for any other compiled call with many lasting arrays: one tuple of them, unboxed at once (the
chain kinematics of the streaming filter's joints readings: chain.sole_measurements_kept).
"""
from __future__ import annotations

from ..numba_cache import interpreted, njit

FIELDS = ("d", "P", "state", "registers", "streams", "outputs")

if interpreted():
    class LoopArgs:
        """The loop's arguments (FIELDS) as plain attributes."""

        __slots__ = FIELDS

        def __init__(self, d, P, state, registers, streams, outputs):
            self.d, self.P, self.state, self.registers, self.streams, self.outputs = (
                d, P, state, registers, streams, outputs)

        def fields(self) -> tuple:
            """(d, P, state, registers, streams, outputs)."""
            return self.d, self.P, self.state, self.registers, self.streams, self.outputs

        def d_and_P(self) -> tuple:
            """(d, P)."""
            return self.d, self.P

    def loop_args(d, P, state, registers, streams, outputs) -> LoopArgs:
        """A LoopArgs of these arrays (d (M, K, 3) and P: the filter's; the rest: registers.py's groups)."""
        return LoopArgs(d, P, state, registers, streams, outputs)

    def args_type(args):
        """What tells LoopArgs (or Bundles) apart for a compiled call (numba_cache.CompiledCall's key): their class."""
        return type(args)

    class Bundle:
        """A tuple of arrays for a compiled call, as the attribute `arrays`."""

        __slots__ = ("arrays",)

        def __init__(self, arrays):
            self.arrays = arrays

    def bundle(arrays: tuple) -> Bundle:
        """A Bundle of these arrays."""
        return Bundle(arrays)
else:
    from numba import typeof, types
    from numba.experimental import structref

    @structref.register
    class LoopArgsType(types.StructRef):
        """numba's type of a LoopArgs: one per combination of its fields' types."""

        def preprocess_fields(self, fields):
            return tuple((name, types.unliteral(t)) for name, t in fields)

    class LoopArgs(structref.StructRefProxy):
        """The loop's arguments (FIELDS), made by loop_args (compiled and cached: numba's own constructor of a
        proxy is compiled again in every process)."""

        __slots__ = ()          # (a field set from Python would be a Python attribute the loop never reads)

        def fields(self) -> tuple:
            """(d, P, state, registers, streams, outputs) as they are now (compiled; the arrays are the ones
            handed to loop_args, or the loop's own d and P)."""
            return _fields(self)

        def d_and_P(self) -> tuple:
            """(d, P) as they are now (compiled): the loop's, after it replaced them."""
            return _d_and_P(self)

    structref.define_proxy(LoopArgs, LoopArgsType, list(FIELDS))

    @njit(cache=True)
    def loop_args(d, P, state, registers, streams, outputs):
        """A LoopArgs of these arrays (d (M, K, 3) and P: the filter's; the rest: registers.py's groups)."""
        return LoopArgs(d, P, state, registers, streams, outputs)

    @njit(cache=True)
    def _fields(args):
        return args.d, args.P, args.state, args.registers, args.streams, args.outputs

    @njit(cache=True)
    def _d_and_P(args):
        return args.d, args.P

    def args_type(args):
        """numba's type of a LoopArgs or a Bundle (numba_cache.CompiledCall's key: the entry point is one per
        type)."""
        return typeof(args)

    @structref.register
    class BundleType(types.StructRef):
        """numba's type of a Bundle: one per type of its tuple."""

        def preprocess_fields(self, fields):
            return tuple((name, types.unliteral(t)) for name, t in fields)

    class Bundle(structref.StructRefProxy):
        """A tuple of arrays for a compiled call (its field `arrays`), made by bundle."""

        __slots__ = ()

    structref.define_proxy(Bundle, BundleType, ["arrays"])

    @njit(cache=True)
    def bundle(arrays):
        """A Bundle of these arrays (a tuple)."""
        return Bundle(arrays)
