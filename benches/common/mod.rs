//! What the bench binaries share: reading `--flag N` options from the command line.

/// The command-line arguments of a bench binary, with `--flag N` lookups.
pub struct Flags(Vec<String>);

impl Flags {
    /// This process's arguments.
    pub fn from_env() -> Self {
        Self(std::env::args().collect())
    }

    /// The number after `flag`, or `default` when the flag is absent or not a number.
    pub fn get(&self, flag: &str, default: u64) -> u64 {
        self.0
            .iter()
            .position(|a| a == flag)
            .and_then(|i| self.0.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    }
}
