//! Writing to standard output without panicking when the reader goes away (`vp2p ... | head`).

use std::io::Write;

/// Prints `text` to stdout; a closed pipe ends the output quietly.
pub fn print(text: &str) {
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|_| out.flush());
}
