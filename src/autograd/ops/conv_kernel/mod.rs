//! The stride-1 convs' f32 products on a micro-kernel of our own, summing all of a conv's
//! kernel taps in registers: AVX-512F where the CPU has it (`avx512.rs`), else AVX2 with FMA
//! (`avx2.rs`, e.g. Zen 3, Intel Core from Haswell to Comet Lake), else none: the `gemm`
//! crate's path, which also stays for f64 and `FOCUSFLOW_CONV_KERNEL=gemm-crate`.
//! `FOCUSFLOW_CONV_KERNEL=avx2` takes the AVX2 kernel on an AVX-512 CPU too (to test and time
//! it there). `tests.rs` checks both kernels against plain f64 loops and each other; the convs'
//! reference tests (`ops/reference_tests.rs`) check the convs that run them.
//!
//! A [`Product`] is `C = sum_t A_t B_t`: for tap `t`, `A_t` (`m x k`) has its rows contiguous
//! (element `(i, l)` at `a + a_off_t + l a_ks + i`) and `B_t` (`k x n`) its columns
//! (`(l, j)` at `b + b_off_t + j b_ns + l`). That is the shape of all three implicit GEMMs:
//!
//! - forward (and the input gradient, the adjoint conv's forward): `A_t` the padded input rows
//!   from the tap's offset (pixels contiguous, `a_ks` one padded channel), `B_t` the tap's
//!   tap-major weights `[co][ci]`: the `kh kw` GEMMs of a block become one pass, with no
//!   packing of either operand and the accumulators never leaving the registers between taps;
//! - weight gradient: `A` the pixel-major input `[p][ci]` (channels contiguous), `B` the output
//!   gradient `[co][p]`, one tap per product.
//!
//! The AVX-512 micro-tile is up to 64 rows (four 16-lane registers, fewer for the last rows,
//! masked past `m`) by 6 columns: per step of `l`, four loads of `A`, six broadcasts of `B`
//! and 24 FMAs. The AVX2 one is 16 rows (two 8-lane registers) by 6 columns, 12 accumulators
//! of the 16 registers. The `gemm` crate packs `B` for every tap of every block and ran its
//! 16-row edge kernel (`x1x6`) on the last 16 of the 208 rows a 12x16 block has
//! (`docs/performance.md`).
//!
//! Each element of `C` is one running fused multiply-add sum from zero, taps in order, `l`
//! ascending within a tap, then added once onto the destination if it accumulates. The tile
//! shape does not change that order, so both kernels give the same bits (`tests.rs` checks the
//! two against each other bit for bit); the `gemm` crate sums in another order and rounds
//! differently. Which of the two a conv takes can depend on the thread count: a conv with fewer
//! row blocks than threads runs on the crate's own threads (`conv_tile::block_par`).

use std::any::TypeId;
use std::sync::OnceLock;

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;
#[cfg(test)]
mod tests;

/// Rows of the AVX-512 micro-tile (four 16-lane registers; four AVX2 tiles of 16): the unit
/// callers split a product's rows by, so that only the last part has a partial tile.
pub(super) const TILE_ROWS: usize = 64;

/// Columns of both kernels' micro-tiles.
const COLS: usize = 6;

/// `C = sum_t A_t B_t`, see the module doc. Offsets and strides are in elements.
#[derive(Clone, Copy, Debug)]
pub(super) struct Product<'a, F> {
    pub m: usize,
    pub n: usize,
    pub k: usize,
    pub a: *const F,
    pub a_ks: usize,
    pub b: *const F,
    pub b_ns: usize,
    /// `(a_off, b_off)` of each tap, summed in this order.
    pub taps: &'a [(usize, usize)],
}

/// Where a product's result goes: element `(i, j)` at `ptr + i rs + j cs`, added to what is
/// there if `accumulate`, else written over it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Dst<F> {
    pub ptr: *mut F,
    pub rs: usize,
    pub cs: usize,
    pub accumulate: bool,
}

/// Our two kernels; same results bit for bit (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Path {
    Avx512,
    Avx2,
}

impl Path {
    /// Whether this CPU runs the path's instructions.
    fn supported(self) -> bool {
        #[cfg(target_arch = "x86_64")]
        let cpu = match self {
            Path::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            Path::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
        };
        #[cfg(not(target_arch = "x86_64"))]
        let cpu = false;
        cpu
    }
}

/// The kernel for `FOCUSFLOW_CONV_KERNEL`'s value `var` on this CPU: unset, the best one it
/// has (AVX-512F, else AVX2 + FMA, else none: the `gemm` crate); `gemm-crate`, none; `avx2`,
/// the AVX2 kernel. An unknown value, or `avx2` on a CPU without it, takes the default and
/// says so on stderr.
fn choose(var: Option<&str>) -> Option<Path> {
    let best = [Path::Avx512, Path::Avx2]
        .into_iter()
        .find(|p| p.supported());
    match var {
        None => best,
        Some("gemm-crate") => None,
        Some("avx2") if Path::Avx2.supported() => Some(Path::Avx2),
        Some(v) => {
            let why = match v {
                "avx2" => "this CPU lacks AVX2 or FMA",
                _ => "not one of avx2, gemm-crate",
            };
            let then = match best {
                Some(Path::Avx512) => "our AVX-512 kernel",
                Some(Path::Avx2) => "our AVX2 kernel",
                None => "the gemm crate",
            };
            eprintln!("warning: FOCUSFLOW_CONV_KERNEL={v}: {why}; the convs run on {then}");
            best
        }
    }
}

/// The kernel [`run`] takes, chosen once per process.
fn chosen() -> Option<Path> {
    static CHOSEN: OnceLock<Option<Path>> = OnceLock::new();
    *CHOSEN.get_or_init(|| choose(std::env::var("FOCUSFLOW_CONV_KERNEL").ok().as_deref()))
}

/// Whether [`run`] takes products of `F`: f32 on a CPU with AVX-512F or AVX2 + FMA, unless
/// `FOCUSFLOW_CONV_KERNEL=gemm-crate` asks for the `gemm` crate's kernels.
pub(super) fn available<F: 'static>() -> bool {
    TypeId::of::<F>() == TypeId::of::<f32>() && chosen().is_some()
}

/// Runs `p` into `dst` on the calling thread.
///
/// # Safety
/// [`available::<F>`] must hold; every element `p` addresses (`A_t`: `m x k`, `B_t`: `k x n`,
/// for every tap) must be readable, every element of `dst` (`m x n`) writable, not aliasing
/// the operands and touched by no other thread during the call.
pub(super) unsafe fn run<F: 'static>(p: &Product<F>, dst: Dst<F>) {
    let path = chosen().filter(|_| available::<F>());
    let path = path.expect("conv kernel: not available for this type or CPU");
    // SAFETY: `path` is supported (`choose` takes no other); the rest is the caller's contract.
    unsafe { run_on(path, p, dst) }
}

/// [`run`] on the kernel `path` (the tests call both).
///
/// # Safety
/// As [`run`], with `F` f32 and `path` supported by the CPU (both asserted).
unsafe fn run_on<F: 'static>(path: Path, p: &Product<F>, dst: Dst<F>) {
    assert!(
        TypeId::of::<F>() == TypeId::of::<f32>(),
        "conv kernel: f32 only"
    );
    assert!(path.supported(), "conv kernel: {path:?} not supported here");
    if p.m == 0 || p.n == 0 {
        return;
    }
    // F is f32 (checked above), so these are the same pointers with their own type.
    let p32 = Product {
        m: p.m,
        n: p.n,
        k: p.k,
        a: p.a.cast::<f32>(),
        a_ks: p.a_ks,
        b: p.b.cast::<f32>(),
        b_ns: p.b_ns,
        taps: p.taps,
    };
    let dst32 = Dst {
        ptr: dst.ptr.cast::<f32>(),
        rs: dst.rs,
        cs: dst.cs,
        accumulate: dst.accumulate,
    };
    #[cfg(target_arch = "x86_64")]
    match path {
        // SAFETY: AVX-512F is present (asserted above); the caller's contract is theirs.
        Path::Avx512 => unsafe { avx512::run(&p32, dst32) },
        // SAFETY: AVX2 and FMA are present (asserted above); the caller's contract is theirs.
        Path::Avx2 => unsafe { avx2::run(&p32, dst32) },
    }
    #[cfg(not(target_arch = "x86_64"))]
    unreachable!("{p32:?} {dst32:?}: no path is supported off x86-64");
}
