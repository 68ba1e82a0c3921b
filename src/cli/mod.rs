//! The `focusflow` command line: one file per subcommand, each with its clap arguments and a
//! `run` function returning `anyhow::Result` (the binary prints the error chain as one line,
//! [`error_line`], and exits 1).

pub mod bench;
pub mod bench_model;
pub mod bench_sgemm;
pub mod convert;
pub mod demo;
pub mod eval;
pub mod eval_flows;
pub mod infer;
pub mod infer_frames;
pub mod info;
pub mod keypoints;
pub mod study;
pub mod synth;
pub mod train;
pub mod viz;

/// The one line the binary prints for an error: the message, then each cause of its chain, joined
/// by ": ", every cause said once. The crate's own error types say their cause in their message
/// and return none from `source()`; a cause whose text the line already holds is left out, for
/// errors of other crates that do both (the `image` crate's decoding errors, which `{:#}` would
/// print two or three times).
pub fn error_line(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if line.is_empty() {
            line = text;
        } else if !line.contains(&text) {
            line.push_str(": ");
            line.push_str(&text);
        }
    }
    line
}

#[cfg(test)]
mod tests {
    use super::error_line;
    use anyhow::Context;

    /// An error that says its cause and also returns it, as `image::ImageError` does.
    #[derive(Debug)]
    struct Embeds(std::io::Error);

    impl std::fmt::Display for Embeds {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "decoding failed: {}", self.0)
        }
    }

    impl std::error::Error for Embeds {
        fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
            Some(&self.0)
        }
    }

    fn count(line: &str, cause: &str) -> usize {
        line.matches(cause).count()
    }

    #[test]
    fn each_cause_is_said_once() {
        let cause = "chunk appeared before IHDR";
        let inner = Embeds(std::io::Error::other(cause));
        let err = Err::<(), _>(inner)
            .context("reading frame.png")
            .unwrap_err();
        // What `{:#}` printed: the cause twice.
        assert_eq!(count(&format!("{err:#}"), cause), 2);
        let line = error_line(&err);
        assert_eq!(line, format!("reading frame.png: decoding failed: {cause}"));
        // A context over a plain cause keeps both.
        let err = Err::<(), _>(std::io::Error::other("disk full"))
            .context("writing out.flo")
            .unwrap_err();
        assert_eq!(error_line(&err), "writing out.flo: disk full");
    }

    /// A garbage PNG read through the `image` crate: its decoder's message once, not three times.
    #[test]
    fn image_decoding_errors_say_their_cause_once() {
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.png");
        std::fs::write(&bad, b"\x89PNG\r\n\x1a\nnot really").unwrap();
        let err = image::open(&bad).unwrap_err();
        let deepest = {
            let mut e: &dyn std::error::Error = &err;
            while let Some(next) = e.source() {
                e = next;
            }
            e.to_string()
        };
        let err = anyhow::Error::from(err).context(format!("cannot read {}", bad.display()));
        assert!(count(&format!("{err:#}"), &deepest) > 1, "{err:#}");
        assert_eq!(
            count(&error_line(&err), &deepest),
            1,
            "{}",
            error_line(&err)
        );
    }
}
