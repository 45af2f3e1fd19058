//! `skelstream-skeleton`: the skeleton stage's process (`skelstream_stages::skeleton`).

#[global_allocator]
static ALLOC: skelstream_runtime::process::CountingAlloc =
    skelstream_runtime::process::CountingAlloc;

fn main() -> std::process::ExitCode {
    skelstream_stages::skeleton::main()
}
