//! `irle-bench`: irle's benchmarks (`irle_tests::bench`), each against a baseline measured in
//! the same run.

fn main() -> anyhow::Result<()> {
    irle_tests::bench::main()
}
