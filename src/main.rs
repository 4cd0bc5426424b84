//! The `fault-lab` binary: everything lives in the library (`fault_lab::cli`).

fn main() -> std::process::ExitCode {
    match fault_lab::cli::main() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
