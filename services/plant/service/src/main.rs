//! The `plant` stage binary, for deployments that start the stages themselves (`antiskid run`
//! starts the same loop as `antiskid stage plant`): `plant --mode lockstep|realtime --prefix PREFIX
//! --config FILE [--log-level LEVEL]`.
#![forbid(unsafe_code)]

fn main() -> std::process::ExitCode {
    antiskid_runtime::stage::binary_main(antiskid_shared_types::ipc::Stage::Plant, antiskid_plant_service::run)
}
