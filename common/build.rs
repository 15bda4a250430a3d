//! Compiles the wire contract in `proto/` into prost message types.
//! `protox` parses the .proto files in pure Rust, so no `protoc` is needed.

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto_root = "../proto";
    let files = [
        "pulvinus/v1/genome.proto",
        "pulvinus/v1/evaluation.proto",
        "pulvinus/v1/worker.proto",
    ];
    for file in files {
        println!("cargo:rerun-if-changed={proto_root}/{file}");
    }
    let descriptors = protox::compile(files, [proto_root])?;
    prost_build::Config::new().compile_fds(descriptors)?;
    Ok(())
}
