# needlepick container: a build stage, the slim runtime image, and a test stage.
#   docker build --network host --target runtime -t needlepick .   # the image users run
#   docker build --network host --target test .                    # runs the README's test command
#   docker run --rm -p 127.0.0.1:8080:8080 needlepick              # then open the URL it prints
# The stages are in this order because Docker's classic builder (DOCKER_BUILDKIT=0) builds every
# stage before the target in file order: `--target runtime` then never runs the tests. Always
# name the target (without one the last stage, test, is built). scripts/container-test builds and
# checks this image the way a user runs it; README "Docker" has the commands.
#
# Behind a TLS-inspecting proxy, pass its CA certificates (PEM, public, not a secret) so that npm
# trusts them in the build stage; TLS verification stays on:
#   --build-arg EXTRA_CA_CERTS="$(cat /usr/local/share/ca-certificates/*.crt)"
# They stay in the build and test stages; the runtime image downloads nothing over TLS.

FROM debian:bookworm AS build
ARG EXTRA_CA_CERTS=""
ENV DEBIAN_FRONTEND=noninteractive
# Debian's Node.js takes extra CAs from this file (its own bundle does not hold the proxy's).
ENV NODE_EXTRA_CA_CERTS=/etc/ssl/certs/ca-certificates.crt
# A one-shot build: a compiler cache would only grow the layer.
ENV CCACHE_DISABLE=1
WORKDIR /src
# Only what builds needlepick and firmware_sim (no test tools), and the status page's npm
# packages: copy just the set-up and the package files first so that this layer caches.
COPY scripts/setup scripts/setup
COPY web/package.json web/package-lock.json web/
# What the base image holds, before anything is installed: the runtime stage adds only the
# libraries it lacks (scripts/runtime-libs).
RUN dpkg-query -W -f='${Package}\n' > /base-packages \
    && apt-get update -q \
    && apt-get install -y -q --no-install-recommends ca-certificates \
    && if [ -n "$EXTRA_CA_CERTS" ]; then \
         printf '%s\n' "$EXTRA_CA_CERTS" > /usr/local/share/ca-certificates/build-extra.crt \
         && update-ca-certificates; \
       fi \
    && scripts/setup --build-only
COPY . .
# The code the whole test suite runs on in CI (scripts/build: -O2, assertions off, warnings as
# errors), only the two executables, installed (stripped) into /opt/needlepick: bin/ and
# share/needlepick/{config,web} (README "Install"). Then the shared libraries they load that the
# base image lacks, and their packages' copyright files (scripts/runtime-libs; the sizes go to
# build/runtime/packages).
RUN NEEDLEPICK_TARGETS="needlepick firmware_sim" scripts/build \
      -DNEEDLEPICK_BUILD_TESTS=OFF -DNEEDLEPICK_BUILD_PERF=OFF \
    && cmake --install build --prefix /opt/needlepick --strip \
    && mkdir -p build/runtime \
    && scripts/runtime-libs --base-packages /base-packages --out build/runtime \
         /opt/needlepick/bin/needlepick /opt/needlepick/bin/firmware_sim > build/runtime/packages

FROM debian:bookworm AS runtime
# Libraries, not packages: apt would add their Depends too (for OpenCV's contrib and codec
# modules that is Qt, Mesa and LLVM, which needlepick never loads). Rebuild the image to update
# them, as for any image.
COPY --from=build /src/build/runtime/lib /usr/local/lib/needlepick
COPY --from=build /src/build/runtime/doc /usr/share/doc
COPY --from=build /src/build/runtime/packages /usr/share/doc/needlepick/runtime-packages
# The installation: the binaries find config/ and web/ in ../share/needlepick beside themselves.
COPY --from=build /opt/needlepick /opt/needlepick
ENV PATH=/opt/needlepick/bin:$PATH
RUN echo /usr/local/lib/needlepick > /etc/ld.so.conf.d/needlepick.conf && ldconfig \
    && if ldd /opt/needlepick/bin/needlepick /opt/needlepick/bin/firmware_sim | grep 'not found'; then \
         exit 1; \
       fi \
    && useradd --system --create-home --home-dir /home/needlepick --shell /usr/sbin/nologin \
         needlepick
USER needlepick
WORKDIR /home/needlepick
# Inside the container the server listens on all interfaces so that a published port reaches it
# (publish it on the host's loopback: -p 127.0.0.1:8080:8080); outside a container needlepick
# listens on loopback only. `run` and the HEALTHCHECK's `health` both read NEEDLEPICK_LISTEN:
# with host networking, set it to a loopback address (-e NEEDLEPICK_LISTEN=127.0.0.1:8080).
# The token: -e NEEDLEPICK_TOKEN=… (else a random one, printed in the URL's fragment).
# SCHED_FIFO is usually refused in a container: the control thread then runs with the default
# scheduler and says so in the printed line's "warnings".
ENV NEEDLEPICK_LISTEN=0.0.0.0:8080
EXPOSE 8080
HEALTHCHECK --interval=5s --timeout=3s --start-period=60s --retries=3 \
  CMD ["/opt/needlepick/bin/needlepick", "health"]
ENTRYPOINT ["/opt/needlepick/bin/needlepick"]
CMD ["run"]

# `docker build --target test .` runs the README's test command headless (chromium included) on
# the build stage's tree, with the test tools added.
FROM build AS test
ENV NEEDLEPICK_IN_CONTAINER=1
RUN scripts/setup \
    && scripts/build -DNEEDLEPICK_BUILD_TESTS=ON -DNEEDLEPICK_BUILD_PERF=ON \
    && scripts/test
