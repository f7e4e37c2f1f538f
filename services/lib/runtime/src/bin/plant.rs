//! The `plant` stage process: a thin wrapper around `antiskid_runtime::stages::run_stage`.
#![forbid(unsafe_code)]

fn main() -> std::process::ExitCode {
    antiskid_runtime::stage_main(antiskid_shared_types::ipc::Stage::Plant)
}
