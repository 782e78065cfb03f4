#!/usr/bin/env bash
# Make a Vulkan driver SAPIEN accepts available, for rendering (videos, ManiSkill envs).
#
# Physics never needs this: pbd_bt.execute.sim runs PhysX with no render device. Only rendering does.
# SAPIEN 3 rejects Debian 12's own lavapipe (Mesa 22); Mesa >= 25 lavapipe from Debian's
# bookworm-backports suite works on CPU. This script
#   1. does nothing when an ICD json for a Mesa >= 25 lavapipe (or any non-lavapipe ICD, e.g.
#      a GPU vendor's) is already installed;
#   2. otherwise adds bookworm-backports to the apt sources (once) and installs
#      mesa-vulkan-drivers + libvulkan1 from it.
# It exports nothing: pbd_bt.execute.sim.vulkan finds the lavapipe ICD json and sets VK_ICD_FILENAMES
# for its own process just before the renderer is imported.
# Set PBD_BT_SKIP_VULKAN=1 to skip (physics-only machines, CI without rendering).
set -euo pipefail

if [ "${PBD_BT_SKIP_VULKAN:-0}" = 1 ]; then
  echo "[setup_vulkan] skipped (PBD_BT_SKIP_VULKAN=1)"
  exit 0
fi
if [ "$(uname -s)" != Linux ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "[setup_vulkan] not a Debian-like Linux: install a Vulkan driver yourself for rendering"
  exit 0
fi

mesa_version() {  # the installed mesa-vulkan-drivers version, e.g. 25.0.7-2~bpo12+1, or empty
  dpkg-query -W -f='${Version}' mesa-vulkan-drivers 2>/dev/null || true
}

usable() {
  local v major
  v=$(mesa_version)
  if [ -n "$v" ]; then
    major=${v%%.*}
    major=${major#*:}
    if [ "$major" -ge 25 ] 2>/dev/null && ls /usr/share/vulkan/icd.d/lvp_icd*.json >/dev/null 2>&1 \
       && ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'; then
      return 0
    fi
  fi
  # A proprietary vendor ICD (nvidia; the Mesa ones ship with mesa-vulkan-drivers) counts too.
  for f in /usr/share/vulkan/icd.d/*.json /etc/vulkan/icd.d/*.json; do
    [ -e "$f" ] || continue
    case "$(basename "$f")" in *nvidia*) return 0 ;; esac
  done
  return 1
}

if usable; then
  echo "[setup_vulkan] usable Vulkan driver present (mesa-vulkan-drivers $(mesa_version))"
  exit 0
fi

. /etc/os-release
codename=${VERSION_CODENAME:-}
if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
if [ -n "$SUDO" ] && ! command -v sudo >/dev/null 2>&1; then
  echo "[setup_vulkan] warning: not root and no sudo; rendering/video will be unavailable" >&2
  exit 0
fi
# Rendering is optional: a failed install warns and leaves physics-only runs working.
trap 'echo "[setup_vulkan] warning: installing the Vulkan driver failed; rendering/video will be unavailable" >&2; exit 0' ERR

if [ "$codename" = bookworm ]; then
  src=/etc/apt/sources.list.d/bookworm-backports.sources
  if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
    echo "[setup_vulkan] adding Debian bookworm-backports to $src"
    $SUDO tee "$src" >/dev/null <<'EOF'
Types: deb
URIs: http://deb.debian.org/debian
Suites: bookworm-backports
Components: main
Signed-By: /usr/share/keyrings/debian-archive-keyring.gpg
EOF
  fi
  echo "[setup_vulkan] installing mesa-vulkan-drivers (Mesa >= 25 lavapipe) from bookworm-backports"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
else
  # Newer releases (trixie and later) ship Mesa >= 25 in their main suite.
  echo "[setup_vulkan] installing mesa-vulkan-drivers libvulkan1"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends \
    mesa-vulkan-drivers libvulkan1 >/dev/null
fi

if usable; then
  echo "[setup_vulkan] done (mesa-vulkan-drivers $(mesa_version))"
else
  echo "[setup_vulkan] warning: no Mesa >= 25 lavapipe after install; rendering/video will be unavailable" >&2
fi
