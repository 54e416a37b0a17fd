"""The plant's ahead-of-time compilation switch, and the fused multiply-add the kernels use.

The physics runs five model evaluations per 2 ms control period; interpreted Python needs about
100 µs for one (bench/), numba about 1 µs. `NUMBA_DISABLE_JIT=1` runs the same source interpreted,
which is how a reader steps through it with a debugger.

`fma(a, b, c)` is a·b + c rounded once (LLVM's llvm.fma.f64). The compiled kernels write their
3 × 3 matrix–vector products out as the fused chains OpenBLAS's dgemv kernels compute (see
`physics/dynamics.py`), so the explicit code gives the same bits as the BLAS calls it replaced.
Interpreted (`NUMBA_DISABLE_JIT=1`, Python 3.11 has no math.fma) it is a·b + c rounded twice:
results may then differ in the last bit, which is fine for stepping through with a debugger.
"""

from __future__ import annotations

import numba

# cache=True keeps compiled code in __pycache__, so a new plant process starts in about a second.
jit = numba.njit(cache=True, fastmath=False, nogil=True)

if numba.config.DISABLE_JIT:

    def fma(a: float, b: float, c: float) -> float:
        return a * b + c

else:
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    @intrinsic
    def _llvm_fma(typingctx, a, b, c):  # noqa: ANN001 - numba intrinsic signature
        if not all(isinstance(t, types.Float) for t in (a, b, c)):
            return None
        sig = types.float64(types.float64, types.float64, types.float64)

        def codegen(context, builder, signature, args):  # noqa: ANN001
            x, y, z = (context.cast(builder, v, t, types.float64) for v, t in zip(args, signature.args))
            double = ir.DoubleType()
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(double, [double] * 3), "llvm.fma.f64")
            return builder.call(fn, [x, y, z])

        return sig, codegen

    @jit
    def fma(a: float, b: float, c: float) -> float:
        return _llvm_fma(a, b, c)
