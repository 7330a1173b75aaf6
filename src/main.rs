//! The `bridgewatch` binary: everything it does lives in [`bridgewatch::cli`].

fn main() -> std::process::ExitCode {
    bridgewatch::cli::main()
}
