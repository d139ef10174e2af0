#!/usr/bin/env bash
# Fly a run with the nodes on two hosts: two network namespaces joined by a veth pair.
#
#   scripts/two_hosts.sh CONFIG [run_maneuver.sh options and overrides ...]
#
# Host "sim" runs the simulator and the recorder, host "gnc" the planner and the tension
# controller. DDS goes over UDP only (config/dds/fastdds_udp_only.xml: no shared memory),
# with discovery on the subnet and both addresses as static peers (ROS_STATIC_PEERS), so
# nothing depends on multicast. Needs root (ip netns); the namespaces are removed on exit.
# Besides run_maneuver.sh's outputs, DIR/link.json holds the bytes that crossed the link.
set -euo pipefail
# shellcheck source=scripts/_env.sh
source "$(dirname "${BASH_SOURCE[0]}")/_env.sh"
die() { echo "two_hosts.sh: $*" >&2; exit 2; }

if [ $# -eq 0 ] || [ "$1" = -h ] || [ "$1" = --help ]; then
    tf_usage "$0"
    [ $# -eq 0 ] && exit 2 || exit 0
fi
[ -f "$1" ] || die "CONFIG '$1' does not exist"
[ "$(id -u)" -eq 0 ] || die 'network namespaces need root'
command -v ip >/dev/null || die "'ip' (iproute2) is not installed"

out=''
args=("$@")
for ((i = 0; i < ${#args[@]}; i++)); do
    [ "${args[$i]}" = --out ] && out=${args[$((i + 1))]:-}
done
[ -n "$out" ] || out="$TF_ROOT/results/two_hosts_$(basename "$1" .yaml)"
args+=(--out "$out")

# Names and a /24 of this run only, so that concurrent runs do not collide.
tag=$$
sim=tf_sim_$tag
gnc=tf_gnc_$tag
subnet=10.$((100 + tag % 100)).$(((tag / 100) % 250)).
sim_ip=${subnet}1
gnc_ip=${subnet}2
cleanup() {
    ip netns del "$sim" 2>/dev/null || true
    ip netns del "$gnc" 2>/dev/null || true
}
trap cleanup EXIT
ip netns add "$sim" || die "cannot create network namespaces ('ip netns add' failed)"
ip netns add "$gnc"
ip link add "veth_s$tag" netns "$sim" type veth peer name "veth_g$tag" netns "$gnc"
for ns in "$sim" "$gnc"; do ip -n "$ns" link set lo up; done
ip -n "$sim" addr add "$sim_ip/24" dev "veth_s$tag"
ip -n "$gnc" addr add "$gnc_ip/24" dev "veth_g$tag"
ip -n "$sim" link set "veth_s$tag" up
ip -n "$gnc" link set "veth_g$tag" up
# DDS discovery multicast leaves through the link (a namespace has no default route).
ip -n "$sim" route add 224.0.0.0/4 dev "veth_s$tag"
ip -n "$gnc" route add 224.0.0.0/4 dev "veth_g$tag"

export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET
export ROS_STATIC_PEERS="$sim_ip;$gnc_ip"
export FASTRTPS_DEFAULT_PROFILES_FILE=$TF_ROOT/config/dds/fastdds_udp_only.xml
export FASTDDS_DEFAULT_PROFILES_FILE=$FASTRTPS_DEFAULT_PROFILES_FILE
export RMW_IMPLEMENTATION=${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}
echo "[two_hosts] sim $sim_ip (simulator, recorder) <-> gnc $gnc_ip (planner," \
     "tension_controller), UDP only"

# The supervisor lives on the sim host, where its watch of the run sees the simulator.
rc=0
ip netns exec "$sim" "$TF_ROOT/scripts/run_maneuver.sh" "${args[@]}" \
    --netns "simulator=$sim" --netns "recorder=$sim" \
    --netns "planner=$gnc" --netns "tension_controller=$gnc" || rc=$?

stats() { ip netns exec "$1" cat "/sys/class/net/$2/statistics/$3"; }
mkdir -p "$out"
cat > "$out/link.json" <<JSON
{"sim": {"address": "$sim_ip", "tx_bytes": $(stats "$sim" "veth_s$tag" tx_bytes),
         "rx_bytes": $(stats "$sim" "veth_s$tag" rx_bytes)},
 "gnc": {"address": "$gnc_ip", "tx_bytes": $(stats "$gnc" "veth_g$tag" tx_bytes),
         "rx_bytes": $(stats "$gnc" "veth_g$tag" rx_bytes)},
 "transport": "UDPv4 only", "profile": "$FASTRTPS_DEFAULT_PROFILES_FILE"}
JSON
echo "[two_hosts] link traffic: $out/link.json"
exit "$rc"
