//! Blocks of output rows ("tiles"), the unit of work of every conv kernel: the im2col GEMMs
//! (`conv_gemm`), the implicit GEMMs (`conv_implicit`) and the weight gradient
//! (`conv_weight_grad`). Each block is output rows `r0..r1` of one image and channel group;
//! the blocks are spread over rayon, and each block's GEMM then runs on one thread with its
//! buffers in cache.

use super::im2col::ConvGeom;
use crate::autograd::gemm::Par;
use crate::autograd::Float;

/// Pixels per block: its im2col buffer (`K x TILE_PIXELS`) then fits in L2 for typical K.
const TILE_PIXELS: usize = 1024;

/// One block of work: output rows `r0..r1` of image `n`, channel group `g`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Tile {
    pub n: usize,
    pub g: usize,
    pub r0: usize,
    pub r1: usize,
    /// Index of the block within its image and group.
    pub index: usize,
}

/// Fewest pixels per block when the map allows, unless that would leave a thread without a
/// block: a block's GEMM has about this many rows, and every block pays for its own halo rows,
/// its GEMM rows rounded up to `conv_implicit`'s `GEMM_ROWS` and one packing of its
/// left operand per tap. At 256 a batch-1 12x16 map (a 96x128 image at 1/8) still splits into
/// one block per core, and batch 2 on two threads makes one block per image (two 6-row blocks
/// per image computed 112 GEMM rows for 96 pixels each, one 12-row block 208 for 192).
const MIN_TILE_PIXELS: usize = 256;

/// Output rows per block: about [`TILE_PIXELS`] pixels, small enough that every thread
/// gets several blocks, but at least [`MIN_TILE_PIXELS`] (or a thread's share of the rows,
/// if that is less).
fn rows_per_tile(geom: &ConvGeom) -> usize {
    let wo = geom.wo.max(1);
    let by_size = (TILE_PIXELS / wo).max(1);
    let threads = rayon::current_num_threads();
    let images = geom.n * geom.groups;
    let by_balance = (geom.ho * images).div_ceil(4 * threads);
    let per_thread = (geom.ho * images).div_ceil(threads);
    let by_balance = by_balance.max(MIN_TILE_PIXELS.div_ceil(wo).min(per_thread));
    by_size.min(by_balance).min(geom.ho.max(1))
}

/// How each block's GEMM may thread: on its own when there are enough blocks to keep every
/// thread busy, else through the GEMM's own threads (a batch-1 1/8-resolution map is a
/// single block: without this it would run on one core).
pub(super) fn block_par(tiles: &[Tile]) -> Par {
    if tiles.len() < rayon::current_num_threads() {
        Par::Auto
    } else {
        Par::Seq
    }
}

/// The blocks of `geom`'s output, image by image and group by group, top to bottom.
pub(super) fn tiles(geom: &ConvGeom) -> Vec<Tile> {
    let rows = rows_per_tile(geom);
    let mut out = Vec::new();
    for n in 0..geom.n {
        for g in 0..geom.groups {
            for (index, r0) in (0..geom.ho).step_by(rows).enumerate() {
                let r1 = (r0 + rows).min(geom.ho);
                out.push(Tile {
                    n,
                    g,
                    r0,
                    r1,
                    index,
                });
            }
        }
    }
    out
}

impl Tile {
    pub(super) fn pixels(&self, geom: &ConvGeom) -> usize {
        (self.r1 - self.r0) * geom.wo
    }

    /// Offset of this block's first output pixel of channel 0 of its group.
    pub(super) fn out_offset(&self, geom: &ConvGeom) -> usize {
        ((self.n * geom.cout + self.g * geom.cout_g()) * geom.ho + self.r0) * geom.wo
    }

    /// Offset of the first input plane of this block's image and group.
    pub(super) fn in_offset(&self, geom: &ConvGeom) -> usize {
        (self.n * geom.cin + self.g * geom.cin_g()) * geom.h * geom.w
    }

    /// The block's `[K, P]` input matrix: the input itself for a pointwise conv (rows are
    /// planes, `h * w` apart), else im2col into `buf`. Returns (pointer, row stride).
    pub(super) fn columns<F: Float>(
        &self,
        geom: &ConvGeom,
        x: &[F],
        buf: &mut Vec<F>,
    ) -> (*const F, isize) {
        let planes = &x[self.in_offset(geom)..][..geom.cin_g() * geom.h * geom.w];
        if geom.pointwise() {
            return (
                planes[self.r0 * geom.w..].as_ptr(),
                (geom.h * geom.w) as isize,
            );
        }
        let p = self.pixels(geom);
        buf.resize(geom.k() * p, F::zero());
        geom.im2col(planes, self.r0, self.r1, buf);
        (buf.as_ptr(), p as isize)
    }
}
