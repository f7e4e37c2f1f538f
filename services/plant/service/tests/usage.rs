//! The `plant` binary started by hand with bad arguments prints its usage and exits 2.

#[test]
fn bad_arguments_print_the_usage_and_exit_2() {
    antiskid_runtime::stage::testing::assert_usage_errors(env!("CARGO_BIN_EXE_plant"));
}
