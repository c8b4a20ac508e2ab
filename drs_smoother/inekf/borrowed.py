"""Arrays the compiled loop borrows from its caller for one call, without reference counting.

numba counts references to every array it holds: each time an array is taken out of a group (a named
tuple such as LoopRegisters, a StructRef's field) or passed to a compiled function that is not inlined, an
atomic increment, and a decrement when it is dropped. The event loop takes its arrays in groups (registers.py)
from its LoopArgs and hands them on per event, so on a log this counting was a tenth of the filter's time, and
reading the LoopArgs' fields (75 arrays) about 1 us of each streaming call. `borrowed_field(struct, "name")`
gives a StructRef's field with the same arrays (same data, shape and strides) with no owner, read without
counting: numba skips the counting of an array without one. The originals stay alive for the call (the
LoopArgs or Bundle holds them, loop_args.py), and a borrowed array must not outlive the call: the loop never
returns one or stores one in its LoopArgs (its d and P are taken from it unborrowed).
"""
from __future__ import annotations

from numba import types
from numba.core import cgutils
from numba.experimental import structref
from numba.extending import intrinsic

from ..numba_cache import interpreted


def _borrow(context, builder, ty, value):
    """value (of numba type ty) with every array in it re-made without its owner (meminfo, parent)."""
    if isinstance(ty, types.Array):
        src = context.make_array(ty)(context, builder, value=value)
        dst = context.make_array(ty)(context, builder)
        for field in ("data", "shape", "strides", "itemsize", "nitems"):
            setattr(dst, field, getattr(src, field))
        dst.meminfo = cgutils.get_null_value(dst.meminfo.type)
        dst.parent = cgutils.get_null_value(dst.parent.type)
        return dst._getvalue()
    if isinstance(ty, types.BaseTuple):
        out = cgutils.get_null_value(context.get_value_type(ty))
        for i, item_ty in enumerate(ty):
            item = builder.extract_value(value, i)
            out = builder.insert_value(out, _borrow(context, builder, item_ty, item), i)
        return out
    context.nrt.incref(builder, ty, value)      # anything else is returned as itself (a new reference)
    return value


@intrinsic
def borrowed_field(typingctx, struct, name):
    """The field `name` (a string literal) of a StructRef (loop_args: LoopArgs, Bundle) with its arrays borrowed,
    read without counting a reference to any of them (`struct.field` counts one to each of its arrays when it is
    read and again when it is dropped). The struct holds them for the call. Compiled code only."""
    if not isinstance(struct, types.StructRef) or not isinstance(name, types.StringLiteral):
        return None
    field = name.literal_value
    field_ty = struct.field_dict[field]

    def codegen(context, builder, signature, args):
        # (numba's own accessor of a StructRef's payload, as its getattr uses it; a numba without it fails the test
        # of this function, tests/test_borrowed.py)
        data = structref._Utils(context, builder, struct).get_data_struct(args[0])
        return _borrow(context, builder, field_ty, getattr(data, field))
    return field_ty(struct, name), codegen


if interpreted():                   # plain Python (numba_cache.interpret_uncompiled): nothing is counted
    def borrowed_field(struct, name):     # noqa: F811
        """The field itself (the interpreted core keeps Python's references)."""
        return getattr(struct, name)
