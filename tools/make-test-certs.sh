#!/bin/sh
# Make a certificate authority and one certificate per Zenoh identity, with the openssl CLI.
#
#   tools/make-test-certs.sh [-H ROUTER_HOST]... [-d DAYS] DIR NAME...
#
# DIR/ca.pem, DIR/ca.key         the CA (created once; an existing one is reused, so more
#                                identities can be added later with the same trust root)
# DIR/router.pem, DIR/router.key the router's server certificate: subjectAltName covers
#                                localhost, 127.0.0.1, ::1 and every -H host (name or address);
#                                made when missing or when -H is given, else kept
# DIR/NAME.pem, DIR/NAME.key     a client certificate with CN=NAME for each NAME: the subject
#                                the router's access_control rules match (cert_common_names)
#
# Keys are ECDSA P-256 (PKCS#8), readable by their owner only. Keep ca.key off the robots:
# whoever holds it can mint any identity.
set -eu

usage() {
    echo "usage: $0 [-H ROUTER_HOST]... [-d DAYS] DIR NAME..." >&2
    exit 2
}

hosts=""
days=365
while getopts "H:d:" opt; do
    case $opt in
    H) hosts="$hosts $OPTARG" ;;
    d) days=$OPTARG ;;
    *) usage ;;
    esac
done
shift $((OPTIND - 1))
[ $# -ge 1 ] || usage
dir=$1
shift
command -v openssl >/dev/null || { echo "$0: openssl not found" >&2; exit 3; }
mkdir -p "$dir"
umask 077

key() { openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null; }

if [ ! -f "$dir/ca.pem" ]; then
    key "$dir/ca.key"
    openssl req -x509 -new -key "$dir/ca.key" -sha256 -days "$days" \
        -subj "/CN=driverwom test CA" -out "$dir/ca.pem" \
        -addext "basicConstraints=critical,CA:TRUE" \
        -addext "keyUsage=critical,keyCertSign,cRLSign"
fi

# sign NAME EXTENSIONS: a leaf certificate for NAME signed by the CA
sign() {
    ext=$(mktemp)
    printf '%s\n' "basicConstraints=critical,CA:FALSE" \
        "keyUsage=critical,digitalSignature,keyEncipherment" "$2" >"$ext"
    key "$dir/$1.key"
    openssl req -new -key "$dir/$1.key" -subj "/CN=$1" -out "$dir/$1.csr"
    openssl x509 -req -in "$dir/$1.csr" -CA "$dir/ca.pem" -CAkey "$dir/ca.key" \
        -CAcreateserial -sha256 -days "$days" -extfile "$ext" -out "$dir/$1.pem" 2>/dev/null
    rm -f "$dir/$1.csr" "$ext"
}

# the router's certificate: made when missing or when -H names hosts, else kept as it is
san="DNS:localhost,IP:127.0.0.1,IP:::1"
[ -f "$dir/router.pem" ] && [ -z "$hosts" ] && san=""
for host in $hosts; do
    case $host in
    *:*) san="$san,IP:$host" ;;        # IPv6
    *[!0-9.]*) san="$san,DNS:$host" ;; # a name
    *) san="$san,IP:$host" ;;          # IPv4
    esac
done
[ -z "$san" ] || sign router "subjectAltName=$san
extendedKeyUsage=serverAuth"
for name in "$@"; do
    case $name in
    router | ca | "" | */* | .*) echo "$0: bad identity name '$name'" >&2; exit 2 ;;
    esac
    sign "$name" "extendedKeyUsage=clientAuth"
done
chmod 644 "$dir"/*.pem
