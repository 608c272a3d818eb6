//! Turning a dependency's panic on malformed bytes into an error, without its message on
//! stderr. For readers whose crates panic on some inputs instead of returning an error
//! (ndarray-npy on impossible shapes, burn-optim on optimizer records without parameter ids):
//! the caller reports one line naming the file instead.
//!
//! The panic hook is process-wide: while `f` runs, a panic on any thread is silenced. Use it
//! only around short, single-threaded reads at start-up.

use std::panic::{catch_unwind, UnwindSafe};

/// Run `f`; `None` if it panicked (its message is not printed).
pub fn catch_quietly<T>(f: impl FnOnce() -> T + UnwindSafe) -> Option<T> {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let result = catch_unwind(f);
    std::panic::set_hook(previous);
    result.ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_none_and_a_value_passes_through() {
        assert_eq!(catch_quietly(|| 7), Some(7));
        assert_eq!(catch_quietly(|| -> i32 { panic!("malformed") }), None);
    }
}
