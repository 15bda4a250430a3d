//! Small helpers for the text the commands print.

/// "1 panel", "2 panels", "0 panels": a count with its noun (a regular
/// English plural).
pub fn count(n: impl Into<u64>, noun: &str) -> String {
    let n = n.into();
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn one_is_singular_and_the_rest_plural() {
        assert_eq!(super::count(1u32, "worker"), "1 worker");
        assert_eq!(super::count(0u32, "panel"), "0 panels");
        assert_eq!(super::count(23u64, "worker"), "23 workers");
    }
}
