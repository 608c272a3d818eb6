//! An error and its causes as the one line a binary prints.

use std::error::Error;

/// `error` and its chain of `source()`s joined by `": "`, each cause only where its text is not
/// already in the line: library errors often repeat their source in their own message
/// (`#[error("{path}: {source}")]`), and printing the chain as well would say it twice.
pub fn error_line(error: &(dyn Error + 'static)) -> String {
    let mut line = String::new();
    let mut next = Some(error);
    while let Some(cause) = next {
        let text = cause.to_string();
        if !line.contains(&text) {
            if !line.is_empty() {
                line.push_str(": ");
            }
            line.push_str(&text);
        }
        next = cause.source();
    }
    line
}

#[cfg(test)]
mod tests {
    use super::error_line;

    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Repeats {
        path: String,
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("loading the model")]
    struct Wraps {
        #[source]
        inner: Repeats,
    }

    fn missing() -> std::io::Error {
        std::io::Error::new(std::io::ErrorKind::NotFound, "No such file or directory")
    }

    #[test]
    fn a_source_already_in_the_message_is_said_once() {
        let e = Repeats {
            path: "a/b.json".into(),
            source: missing(),
        };
        assert_eq!(error_line(&e), "a/b.json: No such file or directory");
    }

    #[test]
    fn causes_not_in_the_message_are_appended_in_order() {
        let e = Wraps {
            inner: Repeats {
                path: "a/b.json".into(),
                source: missing(),
            },
        };
        assert_eq!(
            error_line(&e),
            "loading the model: a/b.json: No such file or directory"
        );
    }
}
