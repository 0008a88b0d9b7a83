"""Interpolation exactly as torch computes it (jax.image.resize is not torch's: see hf-encoders.md)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _align_corners_taps(out_size: jax.Array, in_size: int, slots: int):
    """Source rows (i0, i1) and weights of torch's bilinear align_corners=True for `slots` outputs, of
    which the first out_size are real (the rest are padding)."""
    scale = jnp.where(out_size > 1, (in_size - 1) / jnp.maximum(out_size - 1, 1).astype(jnp.float32), 0.0)
    src = jnp.arange(slots, dtype=jnp.float32) * scale
    i0 = jnp.clip(jnp.floor(src).astype(jnp.int32), 0, in_size - 1)
    i1 = jnp.minimum(i0 + 1, in_size - 1)
    frac = src - i0.astype(jnp.float32)
    return i0, i1, frac, jnp.arange(slots) < out_size


def resize_bilinear_align_corners(
    grid: jax.Array, out_h: jax.Array, out_w: jax.Array, slots: tuple[int, int]
) -> jax.Array:
    """grid [H0, W0, d] -> [slots_h, slots_w, d]: the (out_h, out_w) bilinear resize in the top-left
    corner, zeros elsewhere (torch's interpolate + pad, as ViLT does per image)."""
    h0, w0, _ = grid.shape
    r0, r1, rf, rv = _align_corners_taps(out_h, h0, slots[0])
    c0, c1, cf, cv = _align_corners_taps(out_w, w0, slots[1])
    rows = grid[r0] * (1.0 - rf)[:, None, None] + grid[r1] * rf[:, None, None]  # [sh, W0, d]
    out = rows[:, c0] * (1.0 - cf)[None, :, None] + rows[:, c1] * cf[None, :, None]  # [sh, sw, d]
    return jnp.where((rv[:, None] & cv[None, :])[..., None], out, 0.0)


def _cubic_weights(t: jax.Array, a: float = -0.75) -> jax.Array:
    """torch's cubic convolution weights for taps at offsets -1, 0, 1, 2 of a fractional position t."""

    def near(x):  # |x| <= 1
        return ((a + 2) * x - (a + 3)) * x * x + 1

    def far(x):  # 1 < |x| < 2
        return ((a * x - 5 * a) * x + 8 * a) * x - 4 * a

    return jnp.stack([far(t + 1), near(t), near(1 - t), far(2 - t)], axis=-1)


def _bicubic_axis(x: jax.Array, out_size: int, axis: int) -> jax.Array:
    in_size = x.shape[axis]
    scale = in_size / out_size
    src = (jnp.arange(out_size, dtype=jnp.float32) + 0.5) * scale - 0.5  # align_corners=False, not clamped
    base = jnp.floor(src)
    weights = _cubic_weights(src - base)  # [out, 4]
    taps = jnp.clip(base.astype(jnp.int32)[:, None] + jnp.arange(-1, 3)[None], 0, in_size - 1)  # [out, 4]
    gathered = jnp.take(x, taps, axis=axis)  # the axis becomes [out, 4]
    shape = [1] * gathered.ndim
    shape[axis], shape[axis + 1] = out_size, 4
    return jnp.sum(gathered * weights.reshape(shape), axis=axis + 1)


def resize_bicubic(grid: jax.Array, out_h: int, out_w: int) -> jax.Array:
    """grid [H0, W0, d] -> [out_h, out_w, d]: torch's bicubic interpolate (align_corners=False, a=-0.75)."""
    return _bicubic_axis(_bicubic_axis(grid, out_h, 0), out_w, 1)
