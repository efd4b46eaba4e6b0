"""Winograd minimal filtering F(m x m, 3 x 3) for 3x3, stride-1, padding-1 convolutions (NHWC, HWIO).

`winograd_conv3x3(x, kernel, bias, tile=m)` computes what a stride-1, padding-1 convolution plus bias
computes, with the output cut into m x m tiles (m = 2 or 4), each read from an (m + 2) x (m + 2) input tile:

    Y = A^T [ (G g G^T) . (B^T d B) ] A          (. = elementwise over the (m + 2)^2 tile positions)

The (m + 2)^2 elementwise products summed over input channels are one batched matrix product
(tile position = batch axis, tiles x Cin @ Cin x Cout), which needs (m + 2)^2 / m^2 multiplies per output
and channel pair instead of 9: 4 for F(2x2, 3x3) (2.25 x fewer), 2.25 for F(4x4, 3x3) (4 x fewer).  The
transform matrices (B^T, G, A^T) are Lavin and Gray's, `_MATRICES`.

Shapes: x (N, H, W, Cin), any H, W (the padded input is extended to a multiple of m and the output
cropped); kernel (3, 3, Cin, Cout); bias (Cout,) or None; output (N, H, W, Cout) in x.dtype.  The input and
output transforms are additions of strided slices (no gathers) that XLA fuses into one pass each; the kernel
transform runs per call in float32 (it is tiny).  In bfloat16 the transformed tiles and kernel are rounded
to bfloat16 for the product, which accumulates in float32; the output transform runs in float32.

Accuracy: float32 F(2, 3) agrees with XLA's direct convolution to ~1e-6 of max |y|, F(4, 3) to ~1e-5;
bfloat16 F(2, 3) to the bfloat16 rounding of the output; bfloat16 F(4, 3) is too inexact (the transformed
tiles, up to ~100 x the inputs, lose bits when rounded to bfloat16): use tile=2 in bfloat16.  Measured
errors: docs/performance.md.

`band` (tile rows per step, None = all at once) runs the tiles in a `fori_loop` over horizontal bands, so the
transformed tiles of one band stay in cache and their buffer is reused instead of a fresh ~4x-the-input
array per call (in bfloat16 band=4 is `ops.cpu_conv`'s choice).
"""

from __future__ import annotations

import numpy as np

import jax
import jax.numpy as jnp

_MATRICES = {
    2: (
        np.array([[1, 0, -1, 0], [0, 1, 1, 0], [0, -1, 1, 0], [0, 1, 0, -1]], np.float64),
        np.array([[1, 0, 0], [0.5, 0.5, 0.5], [0.5, -0.5, 0.5], [0, 0, 1]], np.float64),
        np.array([[1, 1, 1, 0], [0, 1, -1, -1]], np.float64),
    ),
    4: (
        np.array([[4, 0, -5, 0, 1, 0], [0, -4, -4, 1, 1, 0], [0, 4, -4, -1, 1, 0],
                  [0, -2, -1, 2, 1, 0], [0, 2, -1, -2, 1, 0], [0, 4, 0, -5, 0, 1]], np.float64),
        np.array([[1 / 4, 0, 0], [-1 / 6, -1 / 6, -1 / 6], [-1 / 6, 1 / 6, -1 / 6],
                  [1 / 24, 1 / 12, 1 / 6], [1 / 24, -1 / 12, 1 / 6], [0, 0, 1]], np.float64),
        np.array([[1, 1, 1, 1, 1, 0], [0, 1, -1, 2, -2, 0], [0, 1, 1, 4, 4, 0], [0, 1, -1, 8, -8, 1]], np.float64),
    ),
}


def winograd_matrices(tile: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B^T, G, A^T) of F(tile x tile, 3 x 3) as float64 numpy arrays."""
    if tile not in _MATRICES:
        raise ValueError(f"tile must be 2 or 4, got {tile!r}")
    return _MATRICES[tile]


def _combine(terms, row):
    """sum_a row[a] * terms[a] over the non-zero coefficients, multiplying only by those other than +-1."""
    out = None
    for coef, term in zip(row, terms):
        if coef:
            part = term if abs(coef) == 1 else term * float(abs(coef))
            out = (part if coef > 0 else -part) if out is None else (out + part if coef > 0 else out - part)
    return out


def winograd_kernel(kernel: jax.Array, tile: int = 2) -> jax.Array:
    """G g G^T of an HWIO (3, 3, Cin, Cout) kernel, float32, as ((tile + 2)^2, Cin, Cout)."""
    _, g, _ = winograd_matrices(tile)
    r = tile + 2
    k = kernel.astype(jnp.float32)
    rows = [k[0], k[1], k[2]]
    t = [_combine(rows, g[i]) for i in range(r)]  # (3, Cin, Cout) per i: column taps
    u = [_combine([ti[0], ti[1], ti[2]], g[j]) for ti in t for j in range(r)]
    return jnp.stack(u)


def _input_transform(xp: jax.Array, tile: int, nth: int, ntw: int) -> jax.Array:
    """B^T d B of every (tile + 2)^2 input tile of the padded input: ((tile + 2)^2, N * nth * ntw, Cin)."""
    bt, _, _ = winograd_matrices(tile)
    r = tile + 2
    n, _, _, c = xp.shape
    ht, wt = nth * tile, ntw * tile
    xf = xp.astype(jnp.float32)
    rows = [xf[:, a:a + ht:tile] for a in range(r)]  # (N, nth, Wp, C): row a of every tile row
    t = jnp.stack([_combine(rows, bt[k]) for k in range(r)])  # (r, N, nth, Wp, C): B^T along H
    cols = [t[:, :, :, b:b + wt:tile] for b in range(r)]  # (r, N, nth, ntw, C)
    v = jnp.stack([_combine(cols, bt[l]) for l in range(r)], axis=1)  # (r, r, N, nth, ntw, C): B along W
    return v.reshape(r * r, n * nth * ntw, c)


def _output_transform(m: jax.Array, tile: int, n: int, nth: int, ntw: int) -> jax.Array:
    """A^T M A of the products ((tile + 2)^2, N * nth * ntw, Cout) -> (N, nth * tile, ntw * tile, Cout)."""
    _, _, at = winograd_matrices(tile)
    r = tile + 2
    cout = m.shape[-1]
    m = m.reshape(r, r, n, nth, ntw, cout)
    s = [_combine([m[k] for k in range(r)], at[i]) for i in range(tile)]  # (r, N, nth, ntw, Cout)
    y = jnp.stack([jnp.stack([_combine([si[l] for l in range(r)], at[j]) for j in range(tile)]) for si in s])
    # y: (tile_i, tile_j, N, nth, ntw, Cout) -> (N, nth, tile_i, ntw, tile_j, Cout)
    y = jnp.transpose(y, (2, 3, 0, 4, 1, 5))
    return y.reshape(n, nth * tile, ntw * tile, cout)


def winograd_conv3x3(x: jax.Array, kernel: jax.Array, bias: jax.Array | None = None, *,
                     tile: int = 2, band: int | None = None) -> jax.Array:
    """`conv_nhwc(x, kernel, bias, stride=1, padding=1)` by Winograd F(tile x tile, 3 x 3), tile 2 or 4.

    x (N, H, W, Cin) float32 or bfloat16, kernel (3, 3, Cin, Cout), bias (Cout,) or None; returns
    (N, H, W, Cout) in x.dtype.  The batched product accumulates in float32.
    """
    if kernel.shape[:2] != (3, 3):
        raise ValueError(f"winograd_conv3x3 needs a 3x3 kernel, got {kernel.shape}")
    if kernel.shape[2] != x.shape[-1]:
        raise ValueError(f"kernel Cin {kernel.shape[2]} != input channels {x.shape[-1]}")
    winograd_matrices(tile)
    n, h, w, _ = x.shape
    cout = kernel.shape[-1]
    nth, ntw = -(-h // tile), -(-w // tile)
    if band is not None and band < nth:
        nb = -(-nth // band)
        nth = nb * band
    else:
        nb, band = 1, nth
    ht, wt = nth * tile, ntw * tile
    # one row/column of zeros before (padding 1), and after: padding 1 plus the extension to whole tiles
    xp = jnp.pad(x, ((0, 0), (1, ht - h + 1), (1, wt - w + 1), (0, 0)))
    mm_dtype = jnp.bfloat16 if x.dtype == jnp.bfloat16 else jnp.float32
    # bfloat16 kernels are rounded like conv_nhwc does before transforming
    u = winograd_kernel(kernel.astype(x.dtype), tile).astype(mm_dtype)

    def rows(xs, nt):
        v = _input_transform(xs, tile, nt, ntw).astype(mm_dtype)
        prod = jnp.einsum("tpc,tco->tpo", v, u, preferred_element_type=jnp.float32)
        return _output_transform(prod, tile, n, nt, ntw)

    if nb == 1:
        y = rows(xp, nth)
    else:  # band tile rows per step: the transformed tiles stay small (cache) and their buffer is reused
        def step(i, out):
            xs = jax.lax.dynamic_slice_in_dim(xp, i * band * tile, band * tile + 2, axis=1)
            return jax.lax.dynamic_update_slice_in_dim(out, rows(xs, band), i * band * tile, axis=1)

        y = jax.lax.fori_loop(0, nb, step, jnp.zeros((n, ht, wt, cout), jnp.float32))
    y = y[:, :h, :w]
    if bias is not None:
        y = y + bias.astype(jnp.float32)
    return y.astype(x.dtype)
