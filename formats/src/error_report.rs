//! How the programs print an error: its chain of causes on one line, each
//! cause once. Many errors already quote their cause in their own message
//! (`d: Is a directory (os error 21)`), so printing every link of the chain
//! would repeat it; a cause whose text the line already holds is skipped.
//! Also whether stderr gets ANSI colours ([`use_colour`]).

use std::io::IsTerminal;

/// The error and its causes, `: `-separated, without repetitions.
pub fn one_line<'a>(
    chain: impl IntoIterator<Item = &'a (dyn std::error::Error + 'static)>,
) -> String {
    let mut line = String::new();
    for cause in chain {
        let text = cause.to_string();
        let text = text.trim();
        if text.is_empty() || line.contains(text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(text);
    }
    line
}

/// Whether to colour stderr: only on a terminal, and never when `NO_COLOR`
/// is set to anything non-empty (<https://no-color.org>).
pub fn use_colour() -> bool {
    let no_color = std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty());
    !no_color && std::io::stderr().is_terminal()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Outer {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn a_cause_quoted_by_its_error_is_printed_once() {
        let e = Outer {
            path: "d".into(),
            source: std::io::Error::from_raw_os_error(21),
        };
        let a = anyhow::Error::new(e).context("reading the board profile");
        let line = one_line(a.chain());
        assert_eq!(line.matches("os error 21").count(), 1, "{line}");
        assert!(line.starts_with("reading the board profile: d: "), "{line}");
    }
}
