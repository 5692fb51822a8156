//! Progress bars of long jobs (evaluation, window collection, training), one style for all.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` units drawn with `template` (indicatif syntax), or a hidden bar when `show`
/// is false. Bars draw on stderr and only on a terminal.
pub fn bar(show: bool, len: u64, template: &str) -> ProgressBar {
    let bar = if show {
        ProgressBar::new(len)
    } else {
        ProgressBar::hidden()
    };
    let style =
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style.progress_chars("=> "));
    bar
}

static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);
static HANDLER: std::sync::Once = std::sync::Once::new();

/// Whether Ctrl-C was pressed since the process started. The first call installs the handler
/// (once per process); long jobs poll this at points where they can write a checkpoint.
pub fn interrupt_requested() -> bool {
    HANDLER.call_once(|| {
        // Without a handler (another library installed one) Ctrl-C keeps its default meaning.
        let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst));
    });
    INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst)
}
