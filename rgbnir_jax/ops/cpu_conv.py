"""The CPU kernels' 2-D convolution (NHWC, HWIO, symmetric zero padding), with hand-written gradients.

`conv2d(x, kernel, stride, padding, bf16_products)` computes `lax.conv_general_dilated(x, kernel, (stride,
stride), ((padding, padding), (padding, padding)), dimension_numbers=("NHWC", "HWIO", "NHWC"))`.

Forward (`forward_conv`): XLA's convolution, or with `bf16_products` (CPUs whose bfloat16 matrix products are
much faster than their convolutions: AMX, Zen 5) bfloat16 ones as matrix products accumulated in float32.

Gradients, for square kernels and 0 <= padding <= k - 1, so that they run through the same fast kernels:

  input gradient   stride 1: dx = forward_conv(g, flip_hw(kernel)^T_io, padding k - 1 - padding), again an
                   NHWC x HWIO stride-1 convolution.  Stride s: per phase of the padded input (s * s of
                   them), a stride-1 convolution of g by the taps of that phase, interleaved.
  weight gradient  dW[dy, dx]^T = g^T @ xpad[:, dy:dy + s ho:s, dx:dx + s wo:s] over all N * ho * wo
                   positions, one (Cout, P) x (P, Cin) product per kernel tap, accumulated in float32.

Why: JAX transposes a convolution into another convolution with the kernel's I/O dimensions relabelled;
inside a `lax.scan` body (the refinement loop's backward) XLA's CPU backend cannot re-layout that kernel and
runs it, and the batch/feature-swapped weight-gradient convolution, on its slow generic path.  Measurements:
docs/performance.md.  Other paddings and non-square kernels use JAX's own rules.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from rgbnir_jax.ops.residual_bits import from_bits, to_bits
from rgbnir_jax.ops.winograd import winograd_conv3x3

_DN = ("NHWC", "HWIO", "NHWC")
SHIFTED_MAX_POSITIONS = 1024  # bfloat16 3x3: per-tap products up to this many output positions, then Winograd
WINOGRAD_WHOLE_MAX_POSITIONS = 4096  # bfloat16 Winograd in one pass up to here, over bands of tile rows above
XLA_FLOAT32_MIN_POSITIONS = 65536  # bfloat16 inputs of <= 64 channels over more positions: XLA's float32 conv


def _xla_conv(x: jax.Array, kernel: jax.Array, stride: int, padding: int) -> jax.Array:
    return jax.lax.conv_general_dilated(x, kernel, (stride, stride), ((padding, padding), (padding, padding)),
                                        dimension_numbers=_DN)


def _shifted_products(x: jax.Array, kernel: jax.Array, padding: int) -> jax.Array:
    """Stride-1 convolution as one (P, Cin) x (Cin, Cout) product per kernel tap, accumulated in float32."""
    kh, kw = kernel.shape[:2]
    h, w = x.shape[1:3]
    xp = jnp.pad(x, ((0, 0), (padding, padding), (padding, padding), (0, 0))) if padding else x
    ho, wo = h + 2 * padding - kh + 1, w + 2 * padding - kw + 1
    y = None
    for dy in range(kh):
        for dx in range(kw):
            tap = jnp.einsum("nhwc,co->nhwo", xp[:, dy:dy + ho, dx:dx + wo], kernel[dy, dx],
                             preferred_element_type=jnp.float32)
            y = tap if y is None else y + tap
    return y.astype(x.dtype)


def forward_conv(x: jax.Array, kernel: jax.Array, stride: int, padding: int, bf16_products: bool = True) -> jax.Array:
    """The convolution itself, in x.dtype (the kernel already cast to it).

    Float32, or `bf16_products` off: XLA's convolution.  Bfloat16 with `bf16_products`: stride-1 convolutions
    as matrix products accumulated in float32 (1x1: one product; 3x3 from 64 channels over more than
    SHIFTED_MAX_POSITIONS outputs: Winograd F(2x2, 3x3), in bands of 4 tile rows above
    WINOGRAD_WHOLE_MAX_POSITIONS; other wide ones: one product per tap), except narrow inputs over more than
    XLA_FLOAT32_MIN_POSITIONS positions, which are memory-bound: XLA's float32 convolution.
    """
    kh, kw, cin, _ = kernel.shape
    if bf16_products and x.dtype == jnp.bfloat16 and stride == 1:
        positions = x.shape[0] * (x.shape[1] + 2 * padding - kh + 1) * (x.shape[2] + 2 * padding - kw + 1)
        if kh == kw == 1 and padding == 0:
            return jnp.einsum("nhwc,co->nhwo", x, kernel[0, 0], preferred_element_type=jnp.float32).astype(x.dtype)
        if cin <= 64 and positions > XLA_FLOAT32_MIN_POSITIONS:  # memory-bound: XLA's float32 kernel is faster
            return _xla_conv(x.astype(jnp.float32), kernel.astype(jnp.float32), 1, padding).astype(x.dtype)
        if kh == kw == 3 and padding == 1 and cin >= 64 and positions > SHIFTED_MAX_POSITIONS:
            band = None if positions <= WINOGRAD_WHOLE_MAX_POSITIONS else 4
            return winograd_conv3x3(x, kernel, None, tile=2, band=band)
        if cin >= 64 and kh * kw > 1:
            return _shifted_products(x, kernel, padding)
    return _xla_conv(x, kernel, stride, padding)


def _custom_ok(kernel_shape, padding: int) -> bool:
    """Whether the hand-written gradients serve this convolution (any stride)."""
    kh, kw = kernel_shape[:2]
    return kh == kw and 0 <= padding <= kh - 1


def input_grad(g: jax.Array, kernel: jax.Array, padding: int, bf16_products: bool = True) -> jax.Array:
    """Gradient of a stride-1 `conv2d(x, kernel, 1, padding)` w.r.t. x, for the output cotangent g (N, ho, wo, Cout)."""
    k = kernel.shape[0]
    flipped = jnp.swapaxes(jnp.flip(kernel, (0, 1)), 2, 3)  # (k, k, Cout, Cin)
    return forward_conv(g, flipped.astype(g.dtype), 1, k - 1 - padding, bf16_products)


def strided_input_grad(g: jax.Array, kernel: jax.Array, stride: int, padding: int, size: tuple[int, int],
                       bf16_products: bool = True) -> jax.Array:
    """Gradient of `conv2d(x, kernel, stride, padding)` w.r.t. x of spatial `size` (H, W), stride >= 2.

    Polyphase: the padded input's positions r = s a + rho of one phase rho (per axis) receive only the taps
    d = rho + s m, as dx[s a + rho] = sum_m g[a - m] kernel[rho + s m]^T, a stride-1 convolution of g by the
    phase's sub-kernel.  The s * s phase convolutions (k * k taps in all, over the output's positions) are
    interleaved and cropped to x.  (JAX's own rule convolves g dilated with s - 1 zeros by the whole kernel:
    s * s times the products.)
    """
    s, k, p = stride, kernel.shape[0], padding
    n, ho, wo, _ = g.shape
    cin = kernel.shape[2]
    hp, wp = size[0] + 2 * p, size[1] + 2 * p
    ay, ax = -(-hp // s), -(-wp // s)  # positions per phase, the last ones past the padded input
    phases = []
    for ry in range(s):
        row = []
        for rx in range(s):
            my, mx = len(range(ry, k, s)), len(range(rx, k, s))
            if my == 0 or mx == 0:
                row.append(jnp.zeros((n, ay, ax, cin), g.dtype))
                continue
            sub = kernel[ry::s, rx::s][::-1, ::-1]  # (my, mx, Cin, Cout), flipped: a correlation over padded g
            gp = jax.lax.pad(g, jnp.zeros((), g.dtype),
                             ((0, 0, 0), (my - 1, ay - ho, 0), (mx - 1, ax - wo, 0), (0, 0, 0)))
            row.append(forward_conv(gp, jnp.swapaxes(sub, 2, 3).astype(g.dtype), 1, 0, bf16_products))
        phases.append(jnp.stack(row, axis=3))  # (N, ay, ax, s, Cin)
    dx = jnp.stack(phases, axis=2).reshape(n, ay * s, ax * s, cin)
    return dx[:, p:p + size[0], p:p + size[1]]


def weight_grad(x: jax.Array, g: jax.Array, kernel_size: int, padding: int, stride: int = 1) -> jax.Array:
    """Gradient of `conv2d(x, kernel, stride, padding)` w.r.t. its (k, k, Cin, Cout) kernel, in float32.

    One (Cout, P) x (P, Cin) product per tap, P = N * ho * wo, over the tap's (strided) window of the padded
    x, with g transposed once to (Cout, P): in this orientation (not `window^T @ g`, which contracts both
    operands' leading axis) XLA's CPU backend has a bfloat16 kernel for the product.
    """
    k, s = kernel_size, stride
    n, ho, wo, cout = g.shape
    xp = jnp.pad(x, ((0, 0), (padding, padding), (padding, padding), (0, 0))) if padding else x
    g_t = jnp.transpose(g, (3, 0, 1, 2)).reshape(cout, n * ho * wo)
    taps = []
    for dy in range(k):
        for dx in range(k):
            window = xp[:, dy:dy + s * (ho - 1) + 1:s, dx:dx + s * (wo - 1) + 1:s].reshape(n * ho * wo, -1)
            taps.append(jnp.dot(g_t, window, preferred_element_type=jnp.float32))
    return jnp.transpose(jnp.stack(taps).reshape(k, k, cout, x.shape[-1]), (0, 1, 3, 2))


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def conv2d(x: jax.Array, kernel: jax.Array, stride: int = 1, padding: int = 0, bf16_products: bool = True) -> jax.Array:
    """(N, H, W, Cin) x (k, k, Cin, Cout) -> (N, ho, wo, Cout) convolution, in the inputs' dtype (they must agree)."""
    return forward_conv(x, kernel, stride, padding, bf16_products)


def _xla_vjp(x, kernel, g, stride, padding, *, wrt: int):
    """JAX's own gradient of XLA's convolution w.r.t. x (wrt=0) or the kernel (1), in the argument's dtype;
    bfloat16 runs in float32 (XLA's bfloat16 transposed convolutions are much slower on the CPU)."""
    f32 = jnp.float32
    a, b, g32 = x.astype(f32), kernel.astype(f32), g.astype(f32)
    if wrt == 0:
        return jax.vjp(lambda v: _xla_conv(v, b, stride, padding), a)[1](g32)[0].astype(x.dtype)
    return jax.vjp(lambda v: _xla_conv(a, v, stride, padding), b)[1](g32)[0].astype(kernel.dtype)


def _fwd(x, kernel, stride, padding, bf16_products):
    # symbolic_zeros: x and kernel arrive as CustomVJPPrimal(value, perturbed).  x is kept only when a gradient
    # reads it: the weight gradient, or JAX's input gradient for the cases not written here.  With the update block
    # frozen, the refinement loop stores none of its convolutions' inputs.
    x_needed = kernel.perturbed or (x.perturbed and not _custom_ok(kernel.value.shape, padding))
    y = forward_conv(x.value, kernel.value, stride, padding, bf16_products)
    size = jnp.zeros(x.value.shape[1:3] + (0,), x.value.dtype)  # x's (H, W) as a shape: no data
    return y, (to_bits(x.value) if x_needed else None, kernel.value, size)


def _bwd(stride, padding, bf16_products, residuals, g):
    x, kernel, size = residuals
    x = None if x is None else from_bits(x)
    if isinstance(g, jax.custom_derivatives.SymbolicZero):
        return None, None
    k = kernel.shape[0]
    if _custom_ok(kernel.shape, padding):  # computed even when x is not perturbed: then it is dead code
        if stride == 1:
            dx = input_grad(g, kernel, padding, bf16_products)
        else:
            dx = strided_input_grad(g, kernel, stride, padding, size.shape[:2], bf16_products)
    elif x is not None:
        dx = _xla_vjp(x, kernel, g, stride, padding, wrt=0)
    else:  # x not perturbed (it would have been kept)
        dx = None
    if x is None:  # the kernel is not perturbed
        dw = None
    elif _custom_ok(kernel.shape, padding):
        dw = weight_grad(x, g, k, padding, stride).astype(kernel.dtype)
    else:
        dw = _xla_vjp(x, kernel, g, stride, padding, wrt=1)
    if dx is not None:
        dx = dx.astype(g.dtype if x is None else x.dtype)
    return dx, dw


conv2d.defvjp(_fwd, _bwd, symbolic_zeros=True)
