//! `skelstream-tracker`: the tracker stage's process (`skelstream_stages::tracker`).

#[global_allocator]
static ALLOC: skelstream_runtime::process::CountingAlloc =
    skelstream_runtime::process::CountingAlloc;

fn main() -> std::process::ExitCode {
    skelstream_stages::tracker::main()
}
