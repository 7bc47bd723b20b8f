//! The `coupler` command line under test (see Cargo.toml).
fn main() -> std::process::ExitCode {
    coupler::cli::main()
}
