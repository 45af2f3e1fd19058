//! `skelstream-source`: the source stage's process (`skelstream_stages::source`).

#[global_allocator]
static ALLOC: skelstream_runtime::process::CountingAlloc =
    skelstream_runtime::process::CountingAlloc;

fn main() -> std::process::ExitCode {
    skelstream_stages::source::main()
}
