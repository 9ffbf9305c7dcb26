fn main() -> std::process::ExitCode {
    fivebar::cli::main()
}
