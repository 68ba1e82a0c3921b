//! Fails when an op is recorded without a gradient check of the same name.
//!
//! Scans every `.rs` file under `src` (ops of `autograd` and of the networks alike) for the
//! names recorded on the tape and the names given to `gradcheck` / `gradcheck_with`.
//! A recorder's first argument is either a string literal (the op's name) or a variable: a
//! `let` binding in the same function (every string literal of its statement is a name, as in
//! `let name = if relu { "conv2d_relu" } else { "conv2d" };`) or a parameter of a function
//! that is itself a recorder (its callers give the names).

use std::path::{Path, PathBuf};

/// Calls whose first argument is the name of an op being recorded.
const RECORDERS: &[&str] = &[
    "from_op",
    "from_op_shared",
    "unary",
    "sum_or_mean",
    "normalize",
];

/// Calls whose first argument is the name of the op they check.
const CHECKS: &[&str] = &["gradcheck", "gradcheck_with"];

/// Every `.rs` file under `dir`, recursively, sorted.
fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("reading {}: {e}", dir.display()))
        .map(|e| e.expect("directory entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            files.extend(rust_files(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            files.push(path);
        }
    }
    files
}

fn is_ident_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || c == '_'
}

/// The first argument of a call of `name`.
#[derive(Debug, PartialEq)]
enum Arg<'a> {
    /// A string literal that reads as an op name (`[a-z0-9_]+`).
    Literal(&'a str),
    /// A variable, with the byte offset of the call.
    Variable(&'a str, usize),
}

/// The first argument of every call `name(` in `src` (not `fn name(`, not `other_name(`),
/// when it is a string literal or a variable.
fn first_args<'a>(src: &'a str, name: &str) -> Vec<Arg<'a>> {
    let marker = format!("{name}(");
    src.match_indices(&marker)
        .filter_map(|(i, _)| {
            let before = &src[..i];
            if before.ends_with(is_ident_char) || before.trim_end().ends_with("fn") {
                return None;
            }
            let rest = src[i + marker.len()..].trim_start();
            if let Some(lit) = rest.strip_prefix('"') {
                let lit = lit.split('"').next()?;
                let is_name = !lit.is_empty()
                    && lit
                        .chars()
                        .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_');
                return is_name.then_some(Arg::Literal(lit));
            }
            let end = rest.find(|c: char| !is_ident_char(c)).unwrap_or(rest.len());
            let (ident, after) = rest.split_at(end);
            let is_var = !ident.is_empty()
                && !ident.starts_with(|c: char| c.is_ascii_digit())
                && after.trim_start().starts_with([',', ')']);
            is_var.then_some(Arg::Variable(ident, i))
        })
        .collect()
}

/// The names a variable op name can take at byte `at` of `src`: the string literals of its
/// `let` statement in the enclosing function, or `None` when it is a parameter of a recorder
/// (the names come from the recorder's callers). Panics when neither holds.
fn variable_names<'a>(src: &'a str, var: &str, at: usize, file: &str) -> Option<Vec<&'a str>> {
    let before = &src[..at];
    let fn_start = before.rfind("fn ").unwrap_or(0);
    let let_start = before
        .rfind(&format!("let {var} ="))
        .filter(|&l| l > fn_start);
    if let Some(l) = let_start {
        let stmt = src[l..].split(';').next().unwrap_or("");
        let names: Vec<&str> = stmt.split('"').skip(1).step_by(2).collect();
        assert!(
            !names.is_empty(),
            "{file}: op name `{var}` is bound without a string literal"
        );
        return Some(names);
    }
    let enclosing = &src[fn_start + 3..];
    let fn_name = &enclosing[..enclosing.find(|c: char| !is_ident_char(c)).unwrap_or(0)];
    assert!(
        RECORDERS.contains(&fn_name),
        "{file}: op recorded under `{var}`, neither a `let` of string literals nor a \
         parameter of a recorder (in `fn {fn_name}`): add the names to this scanner"
    );
    None
}

#[test]
fn every_op_has_a_gradient_check() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let sources: Vec<(String, String)> = rust_files(&root)
        .into_iter()
        .map(|p| {
            let text = std::fs::read_to_string(&p)
                .unwrap_or_else(|e| panic!("reading {}: {e}", p.display()));
            let name = p.strip_prefix(&root).unwrap_or(&p).display().to_string();
            (name, text)
        })
        .collect();
    assert!(
        sources.iter().any(|(f, _)| f.ends_with("registry.rs")),
        "the scan found this file"
    );
    let mut checked = Vec::new();
    for (_, src) in &sources {
        for check in CHECKS {
            for arg in first_args(src, check) {
                if let Arg::Literal(op) = arg {
                    checked.push(op);
                }
            }
        }
    }
    let mut recorded = Vec::new();
    for (file, src) in &sources {
        for recorder in RECORDERS {
            for arg in first_args(src, recorder) {
                match arg {
                    Arg::Literal(op) => recorded.push((op, file)),
                    Arg::Variable(var, at) => {
                        for op in variable_names(src, var, at, file).unwrap_or_default() {
                            recorded.push((op, file));
                        }
                    }
                }
            }
        }
    }
    assert!(
        recorded.iter().any(|(op, _)| *op == "conv2d_relu"),
        "ops named through a variable are found"
    );
    assert!(
        recorded.iter().any(|(op, _)| *op == "corr_lookup"),
        "ops of the networks are found"
    );
    let missing: Vec<String> = recorded
        .iter()
        .filter(|(op, _)| !checked.contains(op))
        .map(|(op, file)| format!("{op} ({file})"))
        .collect();
    assert!(
        missing.is_empty(),
        "ops without a gradient check: {missing:?}"
    );
}

#[test]
fn first_arguments_are_read_as_names_or_variables() {
    // a made-up recorder `rec`, so that the real scan finds no op in this test
    let src = r#"fn unary(name: &str) { rec(name, y) }
        rec("exp", k); unrec("no"); fn rec(x: u8) {} rec(
            "relu", &x); rec("a name", y); rec(&v, y);"#;
    let args = first_args(src, "rec");
    assert_eq!(args[1..], [Arg::Literal("exp"), Arg::Literal("relu")]);
    let Arg::Variable("name", at) = args[0] else {
        panic!("{args:?}")
    };
    assert_eq!(variable_names(src, "name", at, "t.rs"), None);
    let bound = r#"fn f() { let name = if r { "b_relu" } else { "b" }; rec(name, y) }"#;
    let Arg::Variable(_, at) = first_args(bound, "rec")[0] else {
        panic!("not a variable")
    };
    assert_eq!(
        variable_names(bound, "name", at, "t.rs"),
        Some(vec!["b_relu", "b"])
    );
}
