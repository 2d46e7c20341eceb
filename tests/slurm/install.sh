#!/usr/bin/env bash
# Installs Debian's SLURM (slurm-wlm: slurmctld, slurmd, the client commands) and munge when missing.
# Needs root (the CI machines run as root). The test starts its own daemons (tests/slurm/localcluster.py).
set -euo pipefail
missing=()
for tool in slurmctld:slurm-wlm slurmd:slurm-wlm sbatch:slurm-wlm munged:munge; do
  command -v "${tool%%:*}" >/dev/null 2>&1 || [ -x "/usr/sbin/${tool%%:*}" ] || missing+=("${tool##*:}")
done
if [ ${#missing[@]} -eq 0 ]; then
  echo "slurm-wlm and munge are installed"
  exit 0
fi
if [ "$(id -u)" -ne 0 ]; then
  echo "tests/slurm/install.sh: installing ${missing[*]} needs root (apt-get); run it as root" >&2
  exit 1
fi
packages=$(printf '%s\n' "${missing[@]}" | sort -u)
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
# shellcheck disable=SC2086
apt-get install -y -qq --no-install-recommends $packages
