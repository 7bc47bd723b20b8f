//! `coupler`: the user's entry point. Everything is in [`coupler::cli`].
fn main() -> std::process::ExitCode {
    coupler::cli::main()
}
