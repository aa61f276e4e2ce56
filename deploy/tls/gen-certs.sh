#!/usr/bin/env bash
# Makes the certificates of a tiltfuse site for Zenoh mutual TLS (see deploy/tls/README.md):
# a site CA (created once per folder, kept if present) and one certificate per name, whose
# common name (CN) is the identity the router's access control checks: the camera ids, `fusion`
# for the fusion center, `router` for the router itself.
#
#   deploy/tls/gen-certs.sh OUT_DIR [NAME...]     (default names: router fusion cam1 cam2 cam3)
#
# Writes OUT_DIR/ca.pem (+ ca.key: keep it offline), OUT_DIR/NAME.pem and NAME.key (EC P-256,
# X.509 v3, SAN DNS:localhost, IP:127.0.0.1, DNS:NAME; extra SANs from $TLS_SAN, e.g.
# TLS_SAN="DNS:base-station.local,IP:192.168.10.1"). Validity: $DAYS days (default 825).
set -euo pipefail
if [ $# -lt 1 ]; then
    sed -n '2,11p' "$0" >&2
    exit 2
fi
command -v openssl >/dev/null || { echo "gen-certs: openssl is not installed (apt-get install openssl)" >&2; exit 1; }
OUT=$1
shift
NAMES=("$@")
[ ${#NAMES[@]} -eq 0 ] && NAMES=(router fusion cam1 cam2 cam3)
DAYS=${DAYS:-825}
mkdir -p "$OUT"
cd "$OUT"
umask 077
if [ ! -f ca.pem ] || [ ! -f ca.key ]; then
    openssl req -x509 -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout ca.key -out ca.pem -days "$DAYS" -subj "/CN=tiltfuse-site-ca" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign" \
        -addext "subjectKeyIdentifier=hash" 2>/dev/null
fi
for name in "${NAMES[@]}"; do
    case "$name" in
        *[!A-Za-z0-9_-]*|"") echo "gen-certs: \`$name\` is not a valid id" >&2; exit 1 ;;
    esac
    san="DNS:localhost,IP:127.0.0.1,DNS:$name${TLS_SAN:+,$TLS_SAN}"
    openssl req -new -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes \
        -keyout "$name.key" -out "$name.csr" -subj "/CN=$name" 2>/dev/null
    printf '%s\n' "basicConstraints=critical,CA:FALSE" "keyUsage=critical,digitalSignature" \
        "extendedKeyUsage=serverAuth,clientAuth" "subjectAltName=$san" \
        "subjectKeyIdentifier=hash" "authorityKeyIdentifier=keyid,issuer" > "$name.ext"
    openssl x509 -req -in "$name.csr" -CA ca.pem -CAkey ca.key -CAcreateserial \
        -out "$name.pem" -days "$DAYS" -sha256 -extfile "$name.ext" 2>/dev/null
    rm -f "$name.csr" "$name.ext"
    openssl verify -CAfile ca.pem "$name.pem" >/dev/null
done
chmod 644 ./*.pem
echo "gen-certs: CA and ${NAMES[*]} in $(pwd)" >&2
