#include "common/curve.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <sstream>
#include <utility>
#include <vector>

#include <zmq.h>
#include <zmq.hpp>

#include "common/fs.h"

// A draft option in libzmq 4.3: its number is fixed, but a build without the
// draft API refuses it (EINVAL), so it is set by number and its absence reported.
#ifndef ZMQ_ZAP_ENFORCE_DOMAIN
#define ZMQ_ZAP_ENFORCE_DOMAIN 93
#endif

namespace fleetcal::curve {
namespace {

constexpr const char* kZ85Alphabet =
    "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#";

std::string Trim(const std::string& s) {
  size_t b = s.find_first_not_of(" \t\r");
  if (b == std::string::npos) return "";
  size_t e = s.find_last_not_of(" \t\r");
  return s.substr(b, e - b + 1);
}

// Every key line of a key file, with its line number.
// `bindings` non-null (the allowlist): a key may be followed by
// "worker=NAME", which binds it to that worker id; the id goes there by key.
StatusOr<std::vector<std::pair<int, std::string>>> KeyLines(
    const std::string& path, const std::string& what,
    std::map<std::string, std::string>* bindings = nullptr) {
  auto text = ReadFile(path);
  if (!text.ok()) {
    return InvalidArgument(what + " " + path + " cannot be read: " + text.status().message());
  }
  std::vector<std::pair<int, std::string>> out;
  std::istringstream in(*text);
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    // Z85 has '#' in its alphabet (inside a key, never first: a group's
    // first digit is at most 82), so a line is a key when its first word is
    // one; otherwise '#' starts a comment line. After a key only a '#'
    // comment may follow.
    const std::string t = Trim(line);
    if (t.empty()) continue;
    const size_t space = t.find_first_of(" \t");
    const std::string word = t.substr(0, space);
    const std::string rest = space == std::string::npos ? "" : Trim(t.substr(space));
    if (!IsZ85Key(word) && t[0] == '#') continue;
    if (!IsZ85Key(word)) {
      return InvalidArgument(what + " " + path + " line " + std::to_string(n) +
                             ": not a CURVE key (40 Z85 characters, as `fleetcal keygen` "
                             "writes them)");
    }
    std::string tail = rest;
    if (bindings && tail.rfind("worker=", 0) == 0) {
      const size_t end = tail.find_first_of(" \t");
      const std::string name = tail.substr(7, end == std::string::npos ? end : end - 7);
      if (name.empty() || name[0] == '#') {
        return InvalidArgument(what + " " + path + " line " + std::to_string(n) +
                               ": 'worker=' needs the worker id the key is bound to");
      }
      (*bindings)[word] = name;
      tail = end == std::string::npos ? "" : Trim(tail.substr(end));
    }
    if (!tail.empty() && tail[0] != '#') {
      return InvalidArgument(what + " " + path + " line " + std::to_string(n) + ": text after the key (" +
                             (bindings ? "a key, then optionally worker=ID; " : "one key per line; ") +
                             "'#' starts a comment)");
    }
    out.emplace_back(n, word);
  }
  return out;
}

StatusOr<std::string> SingleKey(const std::string& path, const std::string& what) {
  ASSIGN_OR_RETURN(auto lines, KeyLines(path, what));
  if (lines.size() != 1) {
    return InvalidArgument(what + " " + path + " must hold exactly one key, not " +
                           std::to_string(lines.size()));
  }
  return lines[0].second;
}

std::string Join(const std::string& dir, const std::string& name) {
  return (std::filesystem::path(dir) / name).string();
}

}  // namespace

bool IsZ85Key(const std::string& key) {
  if (key.size() != kZ85KeyChars) return false;
  for (char c : key) {
    if (c == '\0' || std::strchr(kZ85Alphabet, c) == nullptr) return false;
  }
  uint8_t raw[32];
  // zmq_z85_decode also rejects 5-character groups that overflow 32 bits.
  return zmq_z85_decode(raw, key.c_str()) != nullptr;
}

StatusOr<KeyPair> NewKeyPair() {
  char pub[kZ85KeyChars + 1] = {0};
  char sec[kZ85KeyChars + 1] = {0};
  if (zmq_curve_keypair(pub, sec) != 0) {
    return Unimplemented(std::string("this libzmq cannot make CURVE keys (built without "
                                     "libsodium?): ") + zmq_strerror(errno));
  }
  return KeyPair{pub, sec};
}

Status WriteKeyPair(const std::string& dir, const std::string& name, const KeyPair& pair,
                    bool force) {
  if (name.empty() || name.find('/') != std::string::npos || name[0] == '.') {
    return InvalidArgument("keygen: --name must be a plain file name, not '" + name + "'");
  }
  if (!IsZ85Key(pair.public_key) || !IsZ85Key(pair.secret_key)) {
    return InvalidArgument("keygen: the key pair is not Z85");
  }
  const std::string pub = Join(dir, name + ".key");
  const std::string sec = Join(dir, name + ".key_secret");
  if (!force) {
    for (const auto& p : {pub, sec}) {
      if (FileExists(p)) {
        return AlreadyExists("keygen: " + p + " already exists (pass --force to replace the pair)");
      }
    }
  }
  RETURN_IF_ERROR(MakeDirs(dir));
  const std::string header = "# fleetcal CURVE key (Z85), made by `fleetcal keygen`\n";
  {
    // As ssh-keygen does: umask 077 makes the secret 0600 from its first byte
    // on (WriteFileAtomic creates 0644 before the umask). The umask is per
    // process: keygen is single-threaded.
    const mode_t old = ::umask(077);
    Status st = WriteFileAtomic(sec, header + pair.secret_key + "\n");
    ::umask(old);
    RETURN_IF_ERROR(st);
  }
  return WriteFileAtomic(pub, header + pair.public_key + "\n");
}

StatusOr<std::string> ReadPublicKeyFile(const std::string& path) {
  return SingleKey(path, "public key file");
}

StatusOr<KeyPair> ReadSecretKeyFile(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) {
    return InvalidArgument("secret key file " + path + " cannot be read: " + std::strerror(errno));
  }
  if ((st.st_mode & S_IRWXO) != 0) {
    char mode[8];
    std::snprintf(mode, sizeof(mode), "%04o", static_cast<unsigned>(st.st_mode & 07777));
    return InvalidArgument("secret key file " + path + " is accessible by other users (mode " +
                           mode + "): chmod 600 " + path);
  }
  KeyPair pair;
  ASSIGN_OR_RETURN(pair.secret_key, SingleKey(path, "secret key file"));
  char pub[kZ85KeyChars + 1] = {0};
  if (zmq_curve_public(pub, pair.secret_key.c_str()) != 0) {
    return InvalidArgument("secret key file " + path + ": cannot derive its public key: " +
                           zmq_strerror(errno));
  }
  pair.public_key = pub;
  return pair;
}

StatusOr<std::set<std::string>> ReadAllowlistFile(const std::string& path,
                                                  std::map<std::string, std::string>* bound) {
  std::map<std::string, std::string> bindings;
  ASSIGN_OR_RETURN(auto lines, KeyLines(path, "allowlist", &bindings));
  if (bound) *bound = std::move(bindings);
  std::set<std::string> keys;
  for (const auto& [n, key] : lines) keys.insert(key);
  if (keys.empty()) {
    return InvalidArgument("allowlist " + path + " lists no public key: the scheduler would "
                           "admit no one (add the .key files of workers and clients)");
  }
  return keys;
}

std::string KeysDirFromEnvironment() {
  const char* env = std::getenv("FLEETCAL_KEYS_DIR");
  return env && *env ? env : "";
}

KeyFiles ResolveKeyFiles(KeyFiles files, const std::string& role) {
  if (files.dir.empty()) return files;
  auto fill = [&](std::string& file, const std::string& name) {
    if (file.empty()) file = Join(files.dir, name);
  };
  fill(files.secret_key, role + ".key_secret");
  if (role == "scheduler") {
    fill(files.allowed_keys, "allowed_keys");
  } else {
    fill(files.server_key, "scheduler.key");
  }
  return files;
}

StatusOr<ClientKeys> LoadClientKeys(const KeyFiles& given, const std::string& role) {
  const KeyFiles files = ResolveKeyFiles(given, role);
  const std::string& server = files.server_key;
  const std::string& secret = files.secret_key;
  ClientKeys keys;
  if (server.empty() && secret.empty()) return keys;  // CURVE off
  if (server.empty() || secret.empty()) {
    return InvalidArgument(
        "CURVE needs both the scheduler's public key (--server-key) and this " + role +
        "'s secret key (--secret-key), or --keys DIR holding scheduler.key and " + role +
        ".key_secret");
  }
  ASSIGN_OR_RETURN(keys.server_public, ReadPublicKeyFile(server));
  ASSIGN_OR_RETURN(keys.own, ReadSecretKeyFile(secret));
  return keys;
}

Status ApplyClientKeys(zmq::socket_t& socket, const ClientKeys& keys) {
  if (!keys.enabled()) return Status::Ok();
  try {
    socket.set(zmq::sockopt::curve_serverkey, keys.server_public);
    socket.set(zmq::sockopt::curve_publickey, keys.own.public_key);
    socket.set(zmq::sockopt::curve_secretkey, keys.own.secret_key);
  } catch (const zmq::error_t& e) {
    return InvalidArgument(std::string("cannot set the CURVE keys: ") + e.what());
  }
  return Status::Ok();
}

StatusOr<ServerKeys> LoadServerKeys(const KeyFiles& given) {
  const KeyFiles files = ResolveKeyFiles(given, "scheduler");
  const std::string& secret = files.secret_key;
  const std::string& allowed = files.allowed_keys;
  ServerKeys keys;
  if (secret.empty() && allowed.empty()) return keys;  // CURVE off
  if (secret.empty() || allowed.empty()) {
    return InvalidArgument(
        "scheduler: CURVE needs both its secret key (--secret-key) and the allowlist of "
        "public keys (--allowed-keys), or --keys DIR holding scheduler.key_secret and "
        "allowed_keys");
  }
  ASSIGN_OR_RETURN(keys.own, ReadSecretKeyFile(secret));
  ASSIGN_OR_RETURN(keys.allowed, ReadAllowlistFile(allowed, &keys.bound));
  return keys;
}

Status ApplyServerKeys(zmq::socket_t& socket, const KeyPair& own, bool* enforced) {
  try {
    socket.set(zmq::sockopt::curve_server, 1);
    socket.set(zmq::sockopt::curve_secretkey, own.secret_key);
    socket.set(zmq::sockopt::zap_domain, kZapDomain);
  } catch (const zmq::error_t& e) {
    return InvalidArgument(std::string("cannot make the socket a CURVE server: ") + e.what());
  }
  int on = 1;
  bool ok = zmq_setsockopt(socket.handle(), ZMQ_ZAP_ENFORCE_DOMAIN, &on, sizeof(on)) == 0;
  if (enforced) *enforced = ok;
  return Status::Ok();
}

}  // namespace fleetcal::curve
