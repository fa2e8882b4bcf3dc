#!/usr/bin/env bash
# Makes an SROS2 keystore with openssl alone (no ROS installation): the
# layout `ros2 security create_keystore` and `create_enclave` produce.
#
#   launch-scripts/make-keystore.sh DIR ENCLAVE[:ROLE]...
#
#   DIR/public/ca.cert.pem           the CA (identity_ca.cert.pem and
#   DIR/private/ca.key.pem            permissions_ca.cert.pem link to it, as SROS2's)
#   DIR/enclaves/governance.xml|.p7s the domain's rules, signed by the CA
#   DIR/enclaves/<enclave>/          cert.pem key.pem permissions.xml permissions.p7s
#                                    governance.p7s identity_ca.cert.pem permissions_ca.cert.pem
#
# ROLE is what the enclave may do; by default `driver` for an enclave whose
# name ends in "drive" (freeplay drive's is /freeplay_drive), else `node`:
#   node      publishes the surfaces' outputs (state, flutter status, LCO
#             flag), /diagnostics, /clock, /parameter_events, /rosout and
#             service replies; subscribes to air data, commands and service
#             requests;
#   driver    publishes air data and commands only; reads /clock (for
#             --use-sim-time);
#   observer  reads the outputs only;
#   peer      a flight-test station: publishes air data and commands and
#             reads the outputs (freeplay bench --latency-peer's /freeplay_bench).
# Every role also has what every ROS 2 participant uses, as SROS2's
# policies grant: ros_discovery_info (the graph), /parameter_events and
# /rosout.
#
# Governance (SROS2's default, and why): authentication is required, no
# unauthenticated participant is admitted, and discovery, liveliness and
# every topic's data and metadata are ENCRYPTED (AES-GCM), with RTPS
# messages SIGNED. The states reveal the flight condition and the commands
# fly the surface, so both must be secret and unforgeable; encryption also
# authenticates each sample (GCM), where signing alone would leave it readable.
#
# Then: ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce
#       ROS_SECURITY_KEYSTORE=DIR freeplay run   (enclave /freeplay)
set -euo pipefail

if [[ $# -lt 2 || "$1" == -h || "$1" == --help ]]; then
  sed -n '2,30p' "$0" | sed 's/^# \{0,1\}//'
  exit $(( $# < 2 ? 2 : 0 ))
fi
command -v openssl >/dev/null || { echo "make-keystore: needs openssl" >&2; exit 2; }
dir=$1
shift
mkdir -p "$dir/public" "$dir/private" "$dir/enclaves"
dir=$(cd "$dir" && pwd)
days=3650
not_before=$(date -u +%Y-%m-%dT%H:%M:%S)
not_after=$(date -u -d "+$((days - 1)) days" +%Y-%m-%dT%H:%M:%S)

# The CA: one for identities and permissions, as `create_keystore` makes.
if [[ ! -f "$dir/private/ca.key.pem" ]]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$dir/private/ca.key.pem" 2>/dev/null
  openssl req -x509 -new -key "$dir/private/ca.key.pem" -out "$dir/public/ca.cert.pem" -days "$days" \
    -subj "/CN=sros2testCA" -sha256 2>/dev/null
  for f in identity_ca permissions_ca; do
    ln -sf ca.cert.pem "$dir/public/$f.cert.pem"
    ln -sf ca.key.pem "$dir/private/$f.key.pem"
  done
fi

sign() { # sign IN OUT: S/MIME, clear text, by the permissions CA
  openssl smime -sign -text -in "$1" -out "$2" -signer "$dir/public/permissions_ca.cert.pem" \
    -inkey "$dir/private/permissions_ca.key.pem"
}

cat > "$dir/enclaves/governance.xml" <<'XML'
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains><id_range><min>0</min><max>230</max></id_range></domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>SIGN</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>ENCRYPT</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
XML
sign "$dir/enclaves/governance.xml" "$dir/enclaves/governance.p7s"

topics() { for t in "$@"; do printf '          <topic>%s</topic>\n' "$t"; done; }

for spec in "$@"; do
  enclave=${spec%%:*}
  role=${spec#*:}
  [[ "$role" == "$spec" ]] && role=$([[ "$enclave" == *drive ]] && echo driver || echo node)
  [[ "$enclave" == /* ]] || { echo "make-keystore: an enclave is an absolute name (/freeplay), not $enclave" >&2; exit 2; }
  graph=(ros_discovery_info rt/parameter_events)
  case $role in
    node)
      node=${enclave##*/}
      publish=("${graph[@]}" rt/rosout "rt/*/state" "rt/*/flutter_status" "rt/*/lco_flag" rt/diagnostics rt/clock "rr/$node/*" "rr/*/resetReply")
      subscribe=("${graph[@]}" rt/air_data/airspeed rt/air_data/gust "rt/*/command" "rq/$node/*" "rq/*/resetRequest") ;;
    driver)
      # set_parameters: drive's turb: segments set the node's turbulence.
      publish=("${graph[@]}" rt/rosout rt/air_data/airspeed rt/air_data/gust "rt/*/command" "rq/*/set_parametersRequest")
      subscribe=("${graph[@]}" rt/clock "rr/*/set_parametersReply") ;;
    peer)
      publish=("${graph[@]}" rt/rosout rt/air_data/airspeed rt/air_data/gust "rt/*/command")
      subscribe=("${graph[@]}" "rt/*/state" "rt/*/flutter_status" "rt/*/lco_flag" rt/diagnostics rt/clock) ;;
    observer)
      publish=("${graph[@]}" rt/rosout)
      subscribe=("${graph[@]}" "rt/*/state" "rt/*/flutter_status" "rt/*/lco_flag" rt/diagnostics rt/clock) ;;
    *) echo "make-keystore: role $role of $enclave: node, driver, observer or peer" >&2; exit 2 ;;
  esac
  e="$dir/enclaves${enclave}"
  mkdir -p "$e"
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$e/key.pem" 2>/dev/null  # PKCS#8, as SROS2 writes it
  # The subject is the enclave's name (CN=/freeplay); "/" escaped for -subj.
  openssl req -new -key "$e/key.pem" -out "$e/req.pem" -subj "/CN=${enclave//\//\\/}" 2>/dev/null
  openssl x509 -req -in "$e/req.pem" -CA "$dir/public/identity_ca.cert.pem" -CAkey "$dir/private/identity_ca.key.pem" \
    -set_serial "0x$(openssl rand -hex 8)" -out "$e/cert.pem" -days "$days" -sha256 2>/dev/null
  rm -f "$e/req.pem"
  cat > "$e/permissions.xml" <<XML
<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="${enclave}">
      <subject_name>CN=${enclave}</subject_name>
      <validity>
        <not_before>${not_before}</not_before>
        <not_after>${not_after}</not_after>
      </validity>
      <allow_rule>
        <domains><id_range><min>0</min><max>230</max></id_range></domains>
        <publish>
          <topics>
$(topics "${publish[@]}")
          </topics>
        </publish>
        <subscribe>
          <topics>
$(topics "${subscribe[@]}")
          </topics>
        </subscribe>
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
XML
  sign "$e/permissions.xml" "$e/permissions.p7s"
  # As create_enclave: the shared files linked, relative to the enclave.
  up=$(realpath --relative-to="$e" "$dir")
  ln -sf "$up/enclaves/governance.p7s" "$e/governance.p7s"
  ln -sf "$up/public/identity_ca.cert.pem" "$e/identity_ca.cert.pem"
  ln -sf "$up/public/permissions_ca.cert.pem" "$e/permissions_ca.cert.pem"
  echo "make-keystore: $e ($role)"
done
