#!/usr/bin/env bash
# Sets up tracktwin from nothing: system packages (lavapipe Vulkan >= 24.3, libusb), a venv, the Python packages.
# Idempotent: every step checks first, so a second run takes seconds.
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${TRACKTWIN_VENV:-.venv}
MIN_MESA=24.3

log() { printf '[setup] %s\n' "$*"; }
as_root() { if [ "$(id -u)" = 0 ]; then "$@"; else sudo "$@"; fi; }

mesa_version() { dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null | sed -E 's/^[0-9]+://; s/[-+~].*//'; }
version_ge() { [ "$(printf '%s\n%s\n' "$2" "$1" | sort -V | head -n1)" = "$2" ]; }

install_system_packages() {
  local need=()
  local have; have=$(mesa_version || true)
  if [ -z "$have" ] || ! version_ge "$have" "$MIN_MESA"; then need+=(mesa); fi
  dpkg-query -W -f='${Status}' libusb-1.0-0 2>/dev/null | grep -q 'ok installed' || need+=(libusb)
  dpkg-query -W -f='${Status}' libvulkan1 2>/dev/null | grep -q 'ok installed' || need+=(mesa)
  command -v python3 >/dev/null && python3 -c 'import ensurepip, venv' 2>/dev/null || need+=(python)
  if [ ${#need[@]} -eq 0 ]; then log "system packages present (mesa-vulkan-drivers $have)"; return; fi
  command -v apt-get >/dev/null || { echo "setup: need apt-get (Debian 12/13) to install Mesa >= $MIN_MESA lavapipe and libusb" >&2; exit 1; }
  local debian; debian=$(cut -d. -f1 /etc/debian_version 2>/dev/null || echo unknown)
  local target=()
  if [ "$debian" = 12 ]; then
    # Debian 12's Mesa 22.3 lavapipe lacks VK_KHR_external_semaphore_fd; backports has 25.x.
    if ! grep -rqs bookworm-backports /etc/apt/sources.list /etc/apt/sources.list.d/; then
      log "adding bookworm-backports"
      echo 'deb http://deb.debian.org/debian bookworm-backports main' | as_root tee /etc/apt/sources.list.d/bookworm-backports.list >/dev/null
    fi
    target=(-t bookworm-backports)
  fi
  log "installing system packages: ${need[*]}"
  as_root apt-get update -qq
  as_root apt-get install -y -qq --no-install-recommends "${target[@]}" mesa-vulkan-drivers libvulkan1
  as_root apt-get install -y -qq --no-install-recommends libusb-1.0-0 ca-certificates
  command -v python3 >/dev/null && python3 -c 'import ensurepip, venv' 2>/dev/null ||
    as_root apt-get install -y -qq --no-install-recommends python3 python3-venv python3-dev
  have=$(mesa_version)
  version_ge "$have" "$MIN_MESA" || { echo "setup: mesa-vulkan-drivers $have < $MIN_MESA; SAPIEN cannot render on lavapipe" >&2; exit 1; }
}

install_python_packages() {
  [ -x "$VENV/bin/python" ] || { log "creating venv $VENV"; python3 -m venv "$VENV"; }
  local py="$VENV/bin/python"
  local stamp="$VENV/.tracktwin-installed"
  local want; want=$(cat pyproject.toml scripts/setup.sh | sha256sum | cut -d' ' -f1)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then log "python packages up to date"; return; fi
  "$py" -m pip install -q --upgrade pip
  if command -v nvidia-smi >/dev/null && nvidia-smi >/dev/null 2>&1; then
    log "NVIDIA GPU found: installing the CUDA build of torch"
    "$py" -m pip install -q "torch>=2.5"
  else
    # The CPU wheel; a plain `torch` would pull a multi-GB CUDA build.
    "$py" -m pip install -q "torch==2.13.0" || "$py" -m pip install -q torch --index-url https://download.pytorch.org/whl/cpu
  fi
  "$py" -m pip install -q -e ".[dev,ray,ros]"
  "$py" -c 'import rclpy' 2>/dev/null || log "note: rclpy wheels exist for Python 3.11 only; --transport rclpy and the rclpy tests need them"
  # sapien pulls opencv-python (GUI build) which shadows the headless one: keep only headless.
  if "$py" -m pip show -q opencv-python >/dev/null 2>&1; then
    "$py" -m pip uninstall -q -y opencv-python
    "$py" -m pip install -q --force-reinstall --no-deps "$("$py" -m pip show opencv-python-headless | awk '/^Version:/{print "opencv-python-headless=="$2}')"
  fi
  echo "$want" > "$stamp"
  log "python packages installed"
}

# Stock Fast DDS subscribers (rclpy) get the kernel's default UDP receive buffer, and a 848x480 depth image
# (814 KB) arriving in one burst overflows the usual 208 KiB: the ROS 2 DDS tuning guide raises it.
tune_udp_buffers() {
  local want=16777216 have
  have=$(cat /proc/sys/net/core/rmem_default 2>/dev/null || echo 0)
  if [ "$have" -ge "$want" ]; then return; fi
  if [ -n "${TRACKTWIN_NO_SYSCTL:-}" ] || [ "$(id -u)" != 0 ] || \
     ! sysctl -q -w net.core.rmem_max=$want net.core.rmem_default=$want >/dev/null 2>&1; then
    log "note: net.core.rmem_default is $have; large images to stock ROS 2 nodes need more (twin ros doctor says how)"
    return
  fi
  log "raised UDP receive buffers for large DDS samples: net.core.rmem_max = rmem_default = $want"
}

install_system_packages
install_python_packages
tune_udp_buffers
