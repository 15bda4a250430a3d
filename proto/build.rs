//! Generates the gRPC service stubs of `proto/pulvinus/v1/worker.proto`.
//! The messages themselves are generated once, in pulvinus-common, and
//! referred to here by `extern_path`.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let files = [
        "pulvinus/v1/genome.proto",
        "pulvinus/v1/evaluation.proto",
        "pulvinus/v1/worker.proto",
    ];
    for file in files {
        println!("cargo:rerun-if-changed={file}");
    }
    let descriptors = protox::compile(files, ["."])?;
    tonic_prost_build::configure()
        .build_server(true)
        .build_client(true)
        .extern_path(".pulvinus.v1", "::pulvinus_common::proto::v1")
        .compile_fds(descriptors)?;
    Ok(())
}
