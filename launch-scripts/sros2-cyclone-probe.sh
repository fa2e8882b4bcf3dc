#!/usr/bin/env bash
# Where SROS2 interop between freeplay (RustDDS 0.15 security) and Eclipse
# Cyclone DDS 0.10.2 (Debian's package, which ships the authentication,
# access-control and crypto plugins) stops. Not in CI: it installs Debian
# packages and builds the Cyclone Python binding against Debian's library,
# and it reports a failure by design until the two interoperate.
#
#   sudo bash launch-scripts/sros2-cyclone-probe.sh
#
# It runs both in a private network namespace with only `lo`, multicast on
# (Cyclone's SPDP must reach RustDDS and back), a secured node (/freeplay)
# and a secured Cyclone peer (/cyclone_peer, role peer) that reads the
# states and publishes an airspeed, and prints what each side says of the
# handshake. Exit 0 if the peer read states and the node took its
# airspeed, 1 otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
sudo=""; [ "$(id -u)" -eq 0 ] || sudo=sudo
work=${FREEPLAY_PROBE_DIR:-/tmp/freeplay-sros2-probe}
mkdir -p "$work"
if [ ! -e /usr/lib/x86_64-linux-gnu/libddsc0debian/libdds_security_auth.so ]; then
  $sudo apt-get update -qq && $sudo apt-get install -y -qq cyclonedds-dev cyclonedds-tools
fi
if [ ! -x "$work/venv/bin/python" ] || ! "$work/venv/bin/python" -c "import cyclonedds" 2>/dev/null; then
  python3 -m venv "$work/venv"
  # The binding's build looks for include/, lib/ and bin/ under one prefix.
  mkdir -p "$work/home" && ln -sfn /usr/include "$work/home/include" && ln -sfn /usr/lib/x86_64-linux-gnu "$work/home/lib" && ln -sfn /usr/bin "$work/home/bin"
  CYCLONEDDS_HOME="$work/home" "$work/venv/bin/pip" install -q "cyclonedds==0.10.2" --no-binary cyclonedds
fi
[ -x target/release/freeplay ] || cargo build --release --quiet
rm -rf "$work/ks"
bash launch-scripts/make-keystore.sh "$work/ks" /freeplay /cyclone_peer:peer > /dev/null
e="$work/ks/enclaves/cyclone_peer"
# IncludeOptionalFields: RustDDS wants dh1 and hash_c1 in the handshake reply.
uri="<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/></Interfaces><AllowMulticast>true</AllowMulticast></General><Security><Authentication><IdentityCA>file:$e/identity_ca.cert.pem</IdentityCA><IdentityCertificate>file:$e/cert.pem</IdentityCertificate><PrivateKey>file:$e/key.pem</PrivateKey><IncludeOptionalFields>true</IncludeOptionalFields></Authentication><AccessControl><PermissionsCA>file:$e/permissions_ca.cert.pem</PermissionsCA><Governance>file:$e/governance.p7s</Governance><Permissions>file:$e/permissions.p7s</Permissions></AccessControl><Cryptographic/></Security><Tracing><Verbosity>finest</Verbosity><OutputFile>$work/cyclone-trace.log</OutputFile></Tracing></Domain></CycloneDDS>"
rm -f "$work/cyclone-trace.log" "$work/peer.json"
export uri work
timeout 90 $sudo unshare -n env uri="$uri" work="$work" bash -c '
  ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo
  export ROS_DOMAIN_ID=78
  RUST_LOG=rustdds::security=info ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE="$work/ks" \
    target/release/freeplay run --no-record --duration 16 > "$work/node.out" 2> "$work/node.err" &
  node=$!
  sleep 2
  CYCLONEDDS_URI="$uri" "$work/venv/bin/python" tests/interop/fleet_peer.py --domain 78 --surfaces stabilator \
    --airspeed 44 --discover 10 --hold 2 --out "$work/peer.json" > "$work/peer.out" 2> "$work/peer.err" || true
  wait $node || true'
states=$(python3 -c "import json; print(len(json.load(open('$work/peer.json'))['states']['stabilator']))" 2>/dev/null || echo "?")
accepted=$(grep -o '[0-9]* inputs accepted' "$work/node.err" | head -1 || true)
echo "sros2-cyclone-probe: the secured Cyclone 0.10.2 peer read $states states; the secured node: ${accepted:-no summary}"
echo "sros2-cyclone-probe: RustDDS (the node) says, most frequent first:"
grep -iE "handshake|signature|dh1|unknown|failed" "$work/node.err" | sed 's/^\[[^]]*\] *//' | cut -c1-160 | sort | uniq -c | sort -rn | head -6
echo "sros2-cyclone-probe: Cyclone's handshake states (its trace):"
grep -o "state=[a-z_]*, event=[A-Z_]*" "$work/cyclone-trace.log" 2>/dev/null | sort | uniq -c | sort -rn | head -6 || true
[ "$states" != "?" ] && [ "$states" -gt 0 ] && [ "${accepted%% *}" != "0" ]
