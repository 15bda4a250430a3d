# pulvinus in a container: the master, the simulation worker and the
# hardware worker in one small image.
#
#   docker build -f deploy/docker/Dockerfile -t pulvinus .      (from the repository root)
#
# The base images are build arguments, for machines that reach no
# registry: deploy/ci/test-compose.sh builds a Debian base locally
# (debootstrap) and the `prebuilt` target, which takes binaries already
# built on the host from deploy/docker/bin/ instead of compiling them here:
#
#   podman build -f deploy/docker/Dockerfile --target prebuilt \
#       --build-arg RUNTIME_IMAGE=localhost/pulvinus-base:bookworm -t pulvinus .
ARG BUILD_IMAGE=rust:1.95-bookworm
ARG RUNTIME_IMAGE=debian:bookworm-slim

# Build stage: the workspace in release mode (protobuf is compiled by protox,
# in Rust: no protoc needed).
FROM ${BUILD_IMAGE} AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bins \
    && install -D -m 0755 -t /out target/release/master target/release/worker target/release/hardware-worker

# The runtime: Debian slim and a non-root user.
FROM ${RUNTIME_IMAGE} AS runtime
RUN groupadd --system --gid 10001 pulvinus \
    && useradd --system --uid 10001 --gid pulvinus --home-dir /runs --shell /usr/sbin/nologin pulvinus \
    && install -d -o pulvinus -g pulvinus -m 0750 /runs
USER pulvinus:pulvinus
WORKDIR /runs
VOLUME ["/runs"]
EXPOSE 50051
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=5s --start-period=5s --retries=3 \
    CMD ["master", "health", "--url", "http://127.0.0.1:50051"]
ENTRYPOINT ["master"]
CMD ["--help"]

# The runtime with binaries built on the host (release, this Debian).
FROM runtime AS prebuilt
COPY deploy/docker/bin/ /usr/local/bin/

# The default: the runtime with the binaries built above.
FROM runtime
COPY --from=build /out/ /usr/local/bin/
