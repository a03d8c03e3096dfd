//! Progress notes of long library calls (the parts of an evaluation), for a
//! binary to show in its log. Nothing is written unless a sink is installed,
//! so that the Python, C and web libraries stay silent.

use std::sync::OnceLock;
use std::time::Instant;

/// Where notes go.
pub type Sink = Box<dyn Fn(&str) + Send + Sync>;

static SINK: OnceLock<Sink> = OnceLock::new();

/// Installs the sink every later note goes to; false if one already was
/// (the first one stays).
pub fn set_sink(sink: Sink) -> bool {
    SINK.set(sink).is_ok()
}

/// Times the parts of one long call and notes each as it ends.
pub struct Laps {
    what: String,
    started: Instant,
}

impl Laps {
    /// Starts the clock of `what` (e.g. "eval of tiny on 200 test tasks").
    pub fn start(what: impl Into<String>) -> Laps {
        Laps { what: what.into(), started: Instant::now() }
    }

    /// Notes that `part` is done, with the time since the start.
    pub fn done(&self, part: &str) {
        if let Some(sink) = SINK.get() {
            sink(&format!(
                "{}: {part} done, {:.1} s elapsed",
                self.what,
                self.started.elapsed().as_secs_f64()
            ));
        }
    }
}
