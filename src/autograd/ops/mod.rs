//! Differentiable ops, one file per family. Each op is a method on [`Var`](super::Var) that
//! computes its value eagerly and records its backward with `Var::from_op("name", ...)`.
//! Every name recorded here must have a `gradcheck("name", ...)` test (see `registry` below).

mod affine;
mod conv;
mod conv_gemm;
mod conv_implicit;
mod conv_input;
mod conv_taps;
mod conv_transpose;
mod conv_weight_grad;
mod dropout;
mod elementwise;
mod im2col;
mod linalg;
mod norm;
mod pool;
mod reduce;
pub mod reference;
mod sample;
mod shape;

pub use conv::Conv2dOpts;
pub use conv_transpose::ConvTranspose2dOpts;

#[cfg(test)]
mod registry {
    //! Fails when an op is recorded without a gradient check of the same name.

    /// The source of every op family, scanned for `from_op("name"` and `gradcheck("name"`.
    const SOURCES: &[(&str, &str)] = &[
        ("elementwise.rs", include_str!("elementwise.rs")),
        ("conv.rs", include_str!("conv.rs")),
        ("conv_transpose.rs", include_str!("conv_transpose.rs")),
        ("reduce.rs", include_str!("reduce.rs")),
        ("shape.rs", include_str!("shape.rs")),
        ("norm.rs", include_str!("norm.rs")),
        ("affine.rs", include_str!("affine.rs")),
        ("sample.rs", include_str!("sample.rs")),
        ("dropout.rs", include_str!("dropout.rs")),
        ("linalg.rs", include_str!("linalg.rs")),
        ("pool.rs", include_str!("pool.rs")),
    ];

    /// Calls whose first argument is the name of an op being recorded.
    const RECORDERS: &[&str] = &[
        "from_op(",
        "from_op_shared(",
        "unary(",
        "sum_or_mean(",
        "normalize(",
    ];

    fn quoted_after<'a>(src: &'a str, marker: &str) -> Vec<&'a str> {
        src.match_indices(marker)
            .filter_map(|(i, _)| {
                let rest = &src[i + marker.len()..];
                let rest = rest.trim_start().strip_prefix('"')?;
                rest.split('"').next()
            })
            .collect()
    }

    #[test]
    fn every_op_has_a_gradient_check() {
        let all: String = SOURCES.iter().map(|(_, s)| *s).collect();
        let checked = quoted_after(&all, "gradcheck(");
        let checked_with = quoted_after(&all, "gradcheck_with(");
        let mut missing = Vec::new();
        for (file, src) in SOURCES {
            for op in RECORDERS.iter().flat_map(|m| quoted_after(src, m)) {
                if !checked.contains(&op) && !checked_with.contains(&op) {
                    missing.push(format!("{op} ({file})"));
                }
            }
        }
        assert!(
            missing.is_empty(),
            "ops without a gradient check: {missing:?}"
        );
    }
}
