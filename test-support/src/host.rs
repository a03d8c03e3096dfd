//! What a benchmark report says about the machine it ran on.

/// The CPU's model name (the first `model name` of /proc/cpuinfo on Linux;
/// the architecture's name where there is none).
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_cpu_has_a_name() {
        assert!(!super::cpu_model().is_empty());
    }
}
