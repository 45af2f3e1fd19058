//! `skelstream-bridge`: the Zenoh bridge's process (`skelstream_bridge::process`).

fn main() -> std::process::ExitCode {
    skelstream_bridge::process::main()
}
