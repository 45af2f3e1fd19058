//! `skelstream-distmap`: the distmap stage's process (`skelstream_stages::distmap`).

#[global_allocator]
static ALLOC: skelstream_runtime::process::CountingAlloc =
    skelstream_runtime::process::CountingAlloc;

fn main() -> std::process::ExitCode {
    skelstream_stages::distmap::main()
}
