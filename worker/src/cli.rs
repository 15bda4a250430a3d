//! What the three binaries (`master`, `worker`, `hardware-worker`) share
//! at their edges: logging set up one way, and errors turned into an exit
//! code and one line on stderr.

/// Logs to stderr at `RUST_LOG`'s level (info by default), in colour only
/// on a terminal, so a redirected log stays plain text.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .init();
}

/// A command's outcome as the process's exit code: success; success for a
/// reader that closed its pipe; or failure, with the error on stderr.
pub fn exit_code(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) if is_broken_pipe(&e) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_text(&e));
            std::process::ExitCode::FAILURE
        }
    }
}

/// An error and its causes on one line, each cause once: some errors
/// (tonic's transport errors) already print their source, which `{:#}`
/// would print again.
pub fn error_text(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.contains(&part) {
            continue;
        }
        if !text.is_empty() {
            text += ": ";
        }
        text += &part;
    }
    text
}

/// Whether `e` is a write to a closed pipe (`master experiment --dry-run |
/// head`): the reader has all it wanted, so the command ends quietly, as
/// Unix tools do. Only a bare write error counts: a command's own write
/// to stdout fails with nothing around it, while a connection that breaks
/// (a worker dialling a TLS port in plain text) comes with the context of
/// what it was doing, and is a failure.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().count() == 1
        && e.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_bare_write_to_a_closed_pipe_ends_quietly() {
        let pipe = || std::io::Error::from(std::io::ErrorKind::BrokenPipe);
        assert!(is_broken_pipe(&anyhow::Error::from(pipe())));
        let in_context = anyhow::Error::from(pipe()).context("no master at http://x:1");
        assert!(!is_broken_pipe(&in_context));
        assert!(!is_broken_pipe(&anyhow::anyhow!("something else")));
    }
}
