#!/usr/bin/env bash
# Camera nodes over a lossy, delayed network, with one node killed and restarted.
#
# Three network namespaces joined by veth pairs: the tracker (`serve --nodes`) in one,
# two camera nodes (two cameras each) in the others, with netem delay, jitter and loss on
# the nodes' links. The nodes replay a scene paced as live cameras on a shared clock
# (`--epoch`); node A is killed mid-run and restarted. Prints the tracker's view of the
# outage, each node camera's latency and bandwidth, and MOTA / IDF1 against the scene's
# ground truth next to a single-process `cuetrack run` of the same scene.
#
# Needs root (ip netns, tc) and a release build:
#   cargo build --release && sudo bash tests/netns/nodes.sh [WORKDIR]
# Environment: DELAY (default 20ms), JITTER (5ms), LOSS (1%), RATE (100mbit), FRAMES (250), KILL_AT_S (4),
# DOWN_S (2), SEED (101).
set -euo pipefail

bin=${CUETRACK:-$(cd "$(dirname "$0")/../.." && pwd)/target/release/cuetrack}
work=${1:-$(mktemp -d /tmp/cuetrack-netns.XXXX)}
delay=${DELAY:-20ms} jitter=${JITTER:-5ms} loss=${LOSS:-1%} rate=${RATE:-100mbit}
frames=${FRAMES:-250} kill_at=${KILL_AT_S:-4} down=${DOWN_S:-2} seed=${SEED:-101}
mkdir -p "$work"
here=$(cd "$(dirname "$0")" && pwd)
cd "$work"
[ -x "$bin" ] || { echo "no $bin: cargo build --release first" >&2; exit 1; }

cleanup() {
    for ns in ct-tracker ct-node-a ct-node-b; do
        ip netns pids "$ns" 2>/dev/null | xargs -r kill 2>/dev/null || true
        ip netns del "$ns" 2>/dev/null || true
    done
}
trap cleanup EXIT
cleanup

# netem where the kernel has it; else (a kernel built without CONFIG_NET_SCH_NETEM) a
# token bucket for the bandwidth, iptables' random drop for the loss, and a relay in front
# of the tracker (tests/netns/delay_relay.py) for the delay and jitter, each way.
port=7447
impair() { # namespace device
    if ip netns exec "$1" tc qdisc add dev "$2" root netem delay "$delay" "$jitter" loss "$loss" rate "$rate" 2>/dev/null; then
        echo "$1/$2: netem delay $delay jitter $jitter loss $loss rate $rate"
    else
        ip netns exec "$1" tc qdisc add dev "$2" root tbf rate "$rate" burst 64kb latency 100ms
        ip netns exec "$1" iptables -A OUTPUT -o "$2" -m statistic --mode random \
            --probability "$(python3 -c "print(float('${loss%\%}') / 100)")" -j DROP
        echo "$1/$2: no netem in this kernel; tbf rate $rate, iptables random drop $loss"
        if [ "${delay%ms}" != 0 ] || [ "${jitter%ms}" != 0 ]; then port=7448; fi
    fi
}

for ns in ct-tracker ct-node-a ct-node-b; do
    ip netns add "$ns"
    ip -n "$ns" link set lo up
done
# tracker 10.77.1.1 <-> node A 10.77.1.2; tracker 10.77.2.1 <-> node B 10.77.2.2
for side in a:1 b:2; do
    n=${side%%:*} net=${side##*:}
    ip link add "t-$n" netns ct-tracker type veth peer name "veth-$n" netns "ct-node-$n"
    ip -n ct-tracker addr add "10.77.$net.1/24" dev "t-$n"
    ip -n "ct-node-$n" addr add "10.77.$net.2/24" dev "veth-$n"
    ip -n ct-tracker link set "t-$n" up
    ip -n "ct-node-$n" link set "veth-$n" up
    # Both directions: the feeds on the node's side, the acknowledgements on the tracker's.
    impair "ct-node-$n" "veth-$n"
    impair ct-tracker "t-$n"
done

if [ ! -f scene/gt.csv ]; then
    "$bin" synth --scenario four-people --seed "$seed" --frames "$frames" --out scene
fi
[ -d bg ] || "$bin" background --input scene/background --rig scene/rig.toml --out bg 2>/dev/null
"$bin" run --input scene --rig scene/rig.toml --background bg --out single.csv 2>/dev/null

RUST_LOG=info ip netns exec ct-tracker "$bin" serve --rig scene/rig.toml --background bg \
    --nodes quic/0.0.0.0:7447 --allow-remote --node-key-file node.key --out split.csv \
    --link 127.0.0.1:0 --gui 127.0.0.1:0 --token netns-test 2> tracker.log &
tracker=$!
if [ "$port" = 7448 ]; then
    for net in 1 2; do
        ip netns exec ct-tracker python3 "$here/delay_relay.py" "10.77.$net.1" 7448 \
            127.0.0.1 7447 "${delay%ms}" "${jitter%ms}" &
    done
    echo "relays in front of the tracker: delay $delay, jitter up to $jitter, each way"
fi
sleep 2
epoch=$(($(date +%s) + 4))
node() { # name address cameras log
    RUST_LOG=info ip netns exec "ct-node-$1" "$bin" node --rig scene/rig.toml --background bg \
        --input scene --cameras "$3" --connect "quic/$2:$port" --epoch "$epoch" \
        --node-key-file node.key 2>> "$4" &
}
node a 10.77.1.1 north-east,north-west node-a.log
node b 10.77.2.1 south-west,south-east node-b.log
pid_b=$!
sleep $((4 + kill_at))
echo "killing node A at $(date +%T.%N | cut -c1-12)"
ip netns pids ct-node-a | xargs -r kill -9
sleep "$down"
echo "restarting node A at $(date +%T.%N | cut -c1-12)"
node a 10.77.1.1 north-east,north-west node-a.log
pid_a=$!
wait "$pid_a" "$pid_b"
# The nodes are done: stop the tracker as Ctrl-C would.
sleep 2
kill -TERM "$tracker"
wait "$tracker" || { echo "tracker failed"; tail -20 tracker.log; exit 1; }

echo "--- the tracker during the outage"
grep -E "lost|back|too few|safety stop:" tracker.log | grep -v "no frame set yet" | sed 's/^[^ ]* *//' | head -20
echo "--- per node camera (5 s windows)"
grep "node camera" tracker.log | grep -v " 0.0 feeds/s" | sed 's/^[^ ]* *//'
echo "--- nodes"
grep -h "node: published" node-a.log node-b.log | sed 's/^[^ ]* *//'
echo "--- accuracy (1 m), single process vs split with the outage"
for t in single split; do
    printf '%s: ' "$t"
    "$bin" eval --gt scene/gt.csv --tracks "$t.csv" --json |
        python3 -c 'import json,sys; m=json.load(sys.stdin); print("MOTA %.3f IDF1 %.3f switches %d FP %d misses %d" % (m["mota"], m["idf1"], m["id_switches"], m["false_positives"], m["misses"]))'
done
echo "work folder: $work"
