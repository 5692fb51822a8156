use std::process::ExitCode;

/// mimalloc instead of the system allocator: burn allocates and frees megabyte-sized tensors
/// at every operation, which glibc serves with fresh mmaps (page faults on every touch);
/// mimalloc reuses the pages (docs/performance.md).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> ExitCode {
    match bnbrl::cli::run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // A reader that closed our stdout early (`bnbrl eval | head`) is not a failure.
            let closed_pipe = e
                .chain()
                .filter_map(|c| c.downcast_ref::<std::io::Error>())
                .any(|io| io.kind() == std::io::ErrorKind::BrokenPipe);
            if closed_pipe {
                return ExitCode::SUCCESS;
            }
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
