# volstyle farm node images, built with the same dependency script as the
# README's two commands and CI (docker/install-deps.sh via docker/build.sh).
#
#   docker build -f docker/Dockerfile -t volstyle:cpu .                   # CPU nodes (lavapipe), the default target
#   docker build -f docker/Dockerfile --target nvidia -t volstyle:nvidia . # NVIDIA nodes
#
#   docker run --rm -v /farm/spool:/spool -v /show:/show volstyle:cpu
#   docker run --rm --gpus all -v /farm/spool:/spool -v /show:/show volstyle:nvidia
#
# Both run `volstyle serve --spool /spool` (the entrypoint is the volstyle
# binary: `docker run IMAGE run /show/job.json --frame 7` runs one job as a
# farm task instead). Mount every directory the specs name (inputs and
# outputs) at the same path as on the submitting hosts: submitted specs hold
# absolute paths. See jobs/farm/README.md#containers.

# ---- build: compile and install into /usr/local -------------------------
FROM debian:12 AS volstyle
WORKDIR /src/volstyle
COPY . .
RUN bash docker/build.sh \
 && cmake --install build --prefix /usr/local \
 && rm -rf build /var/lib/apt/lists/*
# Docker gives each container its own host name, so the spool's same-host
# liveness check (kill(pid, 0) on a claim's owner) never looks into another
# container's PID namespace: do not run workers with --uts=host or one shared
# --hostname (jobs/README.md, NFS caveats).
VOLUME ["/spool"]
ENTRYPOINT ["volstyle"]
CMD ["serve", "--spool", "/spool"]

# ---- NVIDIA nodes ---------------------------------------------------------
# The NVIDIA container toolkit mounts the driver's user-space libraries into
# the container for the capabilities asked here; "graphics" brings
# libGLX_nvidia.so.0, which is NVIDIA's Vulkan driver. Some toolkit versions
# do not mount the Vulkan ICD manifest, so the image carries one that names
# that library; the Vulkan loader then lists the GPU (`volstyle devices`) and
# `auto` prefers it over lavapipe, which stays as the fallback
# (--no-cpu-fallback makes a node without a usable GPU exit 4 instead).
FROM volstyle AS nvidia
ENV NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,graphics,utility
RUN mkdir -p /etc/vulkan/icd.d \
 && printf '%s\n' '{' '  "file_format_version": "1.0.0",' \
      '  "ICD": { "library_path": "libGLX_nvidia.so.0", "api_version": "1.3.0" }' '}' \
      > /etc/vulkan/icd.d/nvidia_icd.json

# ---- CPU nodes (default target: the last stage) ---------------------------
FROM volstyle AS cpu
