use std::process::ExitCode;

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
