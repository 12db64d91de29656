// CURVE keys (ZeroMQ RFC 26) for the scheduler's socket: key pairs as Z85
// text files (`fleetcal keygen` writes NAME.key and NAME.key_secret), the
// allowlist of public keys the scheduler admits, and the socket options of
// both ends. The scheduler's ZAP handler is scheduler/security.h; this file
// is shared with the worker and the clients, so it knows no store or loop.
#pragma once

#include <map>
#include <set>
#include <string>

#include "common/status.h"

namespace zmq {
class socket_t;
}

namespace fleetcal::curve {

inline constexpr size_t kZ85KeyChars = 40;  // a 32-byte key in Z85
// The ZAP domain the scheduler's ROUTER announces; the handler admits only it.
inline constexpr const char* kZapDomain = "fleetcal";

struct KeyPair {
  std::string public_key;  // Z85
  std::string secret_key;  // Z85
};

// Whether `key` is 40 characters of the Z85 alphabet that decode to 32 bytes.
bool IsZ85Key(const std::string& key);

// A fresh pair from libsodium through libzmq.
StatusOr<KeyPair> NewKeyPair();
// Writes DIR/NAME.key (public, 0644) and DIR/NAME.key_secret (0600), each one
// line of Z85. Refuses (AlreadyExists) when either exists, unless `force`.
Status WriteKeyPair(const std::string& dir, const std::string& name, const KeyPair& pair,
                    bool force);

// A public key file: exactly one Z85 key line; '#' comment lines and blank
// lines are skipped ('#' is also a Z85 character: a line whose first word is
// a key is a key line, and may end in a '#' comment).
StatusOr<std::string> ReadPublicKeyFile(const std::string& path);
// A secret key file, as ReadPublicKeyFile, and refused when other users may
// read or write it (group access is allowed: Kubernetes secret volumes with
// fsGroup are group-readable). The public half is derived from the secret.
StatusOr<KeyPair> ReadSecretKeyFile(const std::string& path);
// The allowlist: one Z85 public key per line, comments as above. A key may be
// followed by "worker=ID": that key may then act as that worker only (its
// HELLO, heartbeats and results under any other id are refused); `bound`
// (may be null) receives key -> ID. A bad line is reported with its number;
// an empty list is refused (it would admit no one).
StatusOr<std::set<std::string>> ReadAllowlistFile(
    const std::string& path, std::map<std::string, std::string>* bound = nullptr);

// The key files of one end. Explicit files win over `dir`; `dir` (the
// deploy/README.md layout) gives dir/scheduler.key and dir/<role>.key_secret
// to workers and clients, dir/scheduler.key_secret and dir/allowed_keys to the
// scheduler.
struct KeyFiles {
  std::string dir;
  std::string server_key;    // the scheduler's public key (clients, workers)
  std::string secret_key;    // this end's secret key
  std::string allowed_keys;  // the scheduler only
  bool empty() const {
    return dir.empty() && server_key.empty() && secret_key.empty() && allowed_keys.empty();
  }
};
// $FLEETCAL_KEYS_DIR, or empty when unset.
std::string KeysDirFromEnvironment();
// `files` with the names under `dir` filled in where no explicit file is
// given, for `role` "scheduler", "worker" or "client".
KeyFiles ResolveKeyFiles(KeyFiles files, const std::string& role);

// What a worker or client sets on its DEALER. Disabled (no CURVE) when empty.
struct ClientKeys {
  std::string server_public;
  KeyPair own;
  bool enabled() const { return !server_public.empty(); }
};
// Loads the client side from `files` (role "worker" or "client" names the
// secret key in dir). No files at all: CURVE off. One of the two keys without
// the other is an error, as is any unreadable or malformed file.
StatusOr<ClientKeys> LoadClientKeys(const KeyFiles& files, const std::string& role);
// Sets curve_serverkey/publickey/secretkey; call before connect. No-op when
// disabled.
Status ApplyClientKeys(zmq::socket_t& socket, const ClientKeys& keys);

// The scheduler side: its key pair and the allowlist file.
struct ServerKeys {
  KeyPair own;
  std::set<std::string> allowed;  // Z85 public keys
  std::map<std::string, std::string> bound;  // key -> the only worker id it may use
  bool enabled() const { return !own.secret_key.empty(); }
};
StatusOr<ServerKeys> LoadServerKeys(const KeyFiles& files);
// Makes `socket` a CURVE server in kZapDomain and asks libzmq to enforce the
// domain (ZMQ_ZAP_ENFORCE_DOMAIN: refuse when no ZAP handler answers).
// `*enforced` (may be null) tells whether this libzmq build knows that option;
// the scheduler refuses to start CURVE where it does not (CurveServer::Secure).
// Call before bind.
Status ApplyServerKeys(zmq::socket_t& socket, const KeyPair& own, bool* enforced);

}  // namespace fleetcal::curve
