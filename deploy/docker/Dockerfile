# pulvinus in a container: the master, the simulation worker and the
# hardware worker in one small image.
#
#   docker build -f deploy/docker/Dockerfile -t pulvinus .      (from the repository root)
#
# Build stage: the workspace in release mode (protobuf is compiled by protox,
# in Rust: no protoc needed).
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bins \
    && install -D -m 0755 -t /out target/release/master target/release/worker target/release/hardware-worker

# Runtime stage: Debian slim, the three binaries, a non-root user.
FROM debian:bookworm-slim
RUN groupadd --system --gid 10001 pulvinus \
    && useradd --system --uid 10001 --gid pulvinus --home-dir /runs --shell /usr/sbin/nologin pulvinus \
    && install -d -o pulvinus -g pulvinus -m 0750 /runs
COPY --from=build /out/ /usr/local/bin/
USER pulvinus:pulvinus
WORKDIR /runs
VOLUME ["/runs"]
EXPOSE 50051
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=10s --timeout=5s --start-period=5s --retries=3 \
    CMD ["master", "health", "--url", "http://127.0.0.1:50051"]
ENTRYPOINT ["master"]
CMD ["--help"]
