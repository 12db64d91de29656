// CURVE key files: what keygen writes, what the readers accept and refuse.
#include "common/curve.h"

#include <sys/stat.h>

#include <filesystem>
#include <fstream>

#include <gtest/gtest.h>

#include "common/fs.h"
#include "common/ids.h"

namespace fleetcal::curve {
namespace {

namespace fs = std::filesystem;

class CurveTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("fleetcal-curve-" + RandomHex(4));
    fs::create_directories(dir_);
  }
  void TearDown() override {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  std::string Write(const std::string& name, const std::string& text, mode_t mode = 0600) {
    std::string p = (dir_ / name).string();
    std::ofstream(p) << text;
    ::chmod(p.c_str(), mode);
    return p;
  }
  static mode_t Mode(const std::string& p) {
    struct stat st {};
    ::stat(p.c_str(), &st);
    return st.st_mode & 07777;
  }
  fs::path dir_;
};

TEST_F(CurveTest, KeygenWritesAPairThatReadsBack) {
  auto pair = NewKeyPair();
  ASSERT_TRUE(pair.ok()) << pair.status();
  EXPECT_TRUE(IsZ85Key(pair->public_key));
  EXPECT_TRUE(IsZ85Key(pair->secret_key));
  EXPECT_NE(pair->public_key, NewKeyPair()->public_key);
  const std::string keys = (dir_ / "keys").string();  // created on demand
  ASSERT_TRUE(WriteKeyPair(keys, "worker", *pair, false).ok());
  EXPECT_EQ(Mode(keys + "/worker.key_secret"), 0600u);
  EXPECT_EQ(Mode(keys + "/worker.key") & 0600u, 0600u);
  auto pub = ReadPublicKeyFile(keys + "/worker.key");
  ASSERT_TRUE(pub.ok()) << pub.status();
  EXPECT_EQ(*pub, pair->public_key);
  auto sec = ReadSecretKeyFile(keys + "/worker.key_secret");
  ASSERT_TRUE(sec.ok()) << sec.status();
  EXPECT_EQ(sec->secret_key, pair->secret_key);
  EXPECT_EQ(sec->public_key, pair->public_key);  // derived from the secret
  // The public key file is a valid allowlist on its own (cat *.key > allowed_keys).
  auto allowed = ReadAllowlistFile(keys + "/worker.key");
  ASSERT_TRUE(allowed.ok()) << allowed.status();
  EXPECT_EQ(allowed->count(pair->public_key), 1u);
}

TEST_F(CurveTest, KeygenRefusesToOverwriteUnlessForced) {
  auto first = *NewKeyPair();
  auto second = *NewKeyPair();
  const std::string keys = dir_.string();
  ASSERT_TRUE(WriteKeyPair(keys, "client", first, false).ok());
  Status st = WriteKeyPair(keys, "client", second, false);
  EXPECT_EQ(st.code(), StatusCode::kAlreadyExists);
  EXPECT_NE(st.message().find("client.key"), std::string::npos) << st;
  EXPECT_NE(st.message().find("--force"), std::string::npos) << st;
  EXPECT_EQ(*ReadPublicKeyFile(keys + "/client.key"), first.public_key);  // untouched
  // Only the secret left over (a half-deleted pair) still counts as existing.
  fs::remove(dir_ / "client.key");
  EXPECT_EQ(WriteKeyPair(keys, "client", second, false).code(), StatusCode::kAlreadyExists);
  ASSERT_TRUE(WriteKeyPair(keys, "client", second, true).ok());
  EXPECT_EQ(*ReadPublicKeyFile(keys + "/client.key"), second.public_key);
  EXPECT_EQ(ReadSecretKeyFile(keys + "/client.key_secret")->secret_key, second.secret_key);
  EXPECT_EQ(Mode(keys + "/client.key_secret"), 0600u);
  EXPECT_EQ(WriteKeyPair(keys, "../x", second, false).code(), StatusCode::kInvalidArgument);
}

TEST_F(CurveTest, KeysHoldingTheCommentCharacterReadBack) {
  // '#' is a Z85 digit: a key with one must not be cut at it.
  KeyPair pair;
  for (int i = 0; i < 1000 && pair.public_key.find('#') == std::string::npos; ++i) {
    pair = *NewKeyPair();
  }
  ASSERT_NE(pair.public_key.find('#'), std::string::npos);
  std::string file =
      Write("hash.key", "# a comment line\n" + pair.public_key + "  # and one after\n");
  auto r = ReadPublicKeyFile(file);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(*r, pair.public_key);
  auto list = ReadAllowlistFile(file);
  ASSERT_TRUE(list.ok()) << list.status();
  EXPECT_EQ(list->count(pair.public_key), 1u);
  // Text after a key that is not a comment is an error, not ignored.
  std::string trailing = Write("trailing.key", pair.public_key + " extra\n");
  EXPECT_FALSE(ReadPublicKeyFile(trailing).ok());
}

TEST_F(CurveTest, BadKeyFilesAreRefusedNamingTheFile) {
  const std::string key = NewKeyPair()->public_key;
  std::string missing = (dir_ / "none.key").string();
  auto r = ReadPublicKeyFile(missing);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find(missing), std::string::npos) << r.status();

  std::string shorter = Write("short.key", key.substr(0, 39) + "\n");
  r = ReadPublicKeyFile(shorter);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find(shorter + " line 1"), std::string::npos) << r.status();

  std::string not_z85 = Write("bad.key", "# comment\n" + key.substr(0, 39) + "~\n");
  r = ReadPublicKeyFile(not_z85);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find(not_z85 + " line 2"), std::string::npos) << r.status();

  std::string two = Write("two.key", key + "\n" + key + "\n");
  EXPECT_FALSE(ReadPublicKeyFile(two).ok());
  std::string none = Write("empty.key", "# nothing\n\n");
  EXPECT_FALSE(ReadPublicKeyFile(none).ok());
}

TEST_F(CurveTest, SecretKeyReadableByOthersIsRefused) {
  auto pair = *NewKeyPair();
  std::string open = Write("open.key_secret", pair.secret_key + "\n", 0644);
  auto r = ReadSecretKeyFile(open);
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(r.status().message().find(open), std::string::npos) << r.status();
  EXPECT_NE(r.status().message().find("0644"), std::string::npos) << r.status();
  EXPECT_NE(r.status().message().find("chmod 600"), std::string::npos) << r.status();
  // Group-readable is allowed (Kubernetes secret volumes with fsGroup).
  std::string group = Write("group.key_secret", pair.secret_key + "\n", 0440);
  auto g = ReadSecretKeyFile(group);
  ASSERT_TRUE(g.ok()) << g.status();
  EXPECT_EQ(g->public_key, pair.public_key);
}

TEST_F(CurveTest, AllowlistSkipsCommentsAndNamesABadLine) {
  auto a = *NewKeyPair();
  auto b = *NewKeyPair();
  std::string ok = Write("allowed_keys", "# workers\n" + a.public_key + "   # gpu host 1\n\n  " +
                                             b.public_key + "\n" + a.public_key + "\n", 0644);
  auto list = ReadAllowlistFile(ok);
  ASSERT_TRUE(list.ok()) << list.status();
  EXPECT_EQ(*list, (std::set<std::string>{a.public_key, b.public_key}));

  std::string bad = Write("bad_keys", a.public_key + "\n" + "not-a-key\n", 0644);
  auto r = ReadAllowlistFile(bad);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find(bad + " line 2"), std::string::npos) << r.status();

  std::string empty = Write("no_keys", "# nobody yet\n", 0644);
  r = ReadAllowlistFile(empty);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("admit no one"), std::string::npos) << r.status();
}

TEST_F(CurveTest, AllowlistBindsAKeyToAWorkerIdAndRefusesAnEmptyBinding) {
  auto a = *NewKeyPair();
  auto b = *NewKeyPair();
  std::string ok = Write("bound_keys", a.public_key + " worker=gpu-1  # rack 3\n" + b.public_key + "\n",
                         0644);
  std::map<std::string, std::string> bound;
  auto list = ReadAllowlistFile(ok, &bound);
  ASSERT_TRUE(list.ok()) << list.status();
  EXPECT_EQ(*list, (std::set<std::string>{a.public_key, b.public_key}));
  EXPECT_EQ(bound, (std::map<std::string, std::string>{{a.public_key, "gpu-1"}}));

  for (const std::string tail : {" worker=", " worker= # x", " gpu-1", " worker=gpu-1 extra"}) {
    SCOPED_TRACE(tail);
    std::string bad = Write("bad_bound", a.public_key + tail + "\n", 0644);
    auto r = ReadAllowlistFile(bad, &bound);
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find(bad + " line 1"), std::string::npos) << r.status();
  }
  // A public key file takes no binding.
  std::string key_file = Write("w.key", a.public_key + " worker=gpu-1\n", 0644);
  EXPECT_FALSE(ReadPublicKeyFile(key_file).ok());
}

TEST_F(CurveTest, KeyFolderLayoutOfEachRole) {
  const std::string keys = dir_.string();
  auto sched = *NewKeyPair();
  auto client = *NewKeyPair();
  ASSERT_TRUE(WriteKeyPair(keys, "scheduler", sched, false).ok());
  ASSERT_TRUE(WriteKeyPair(keys, "client", client, false).ok());
  Write("allowed_keys", client.public_key + "\n", 0644);

  KeyFiles files;
  files.dir = keys;
  auto c = LoadClientKeys(files, "client");
  ASSERT_TRUE(c.ok()) << c.status();
  EXPECT_TRUE(c->enabled());
  EXPECT_EQ(c->server_public, sched.public_key);
  EXPECT_EQ(c->own.public_key, client.public_key);
  // No worker pair in the folder: the error names the missing file.
  auto w = LoadClientKeys(files, "worker");
  ASSERT_FALSE(w.ok());
  EXPECT_NE(w.status().message().find("worker.key_secret"), std::string::npos) << w.status();

  auto s = LoadServerKeys(files);
  ASSERT_TRUE(s.ok()) << s.status();
  EXPECT_EQ(s->own.public_key, sched.public_key);
  EXPECT_EQ(s->allowed, (std::set<std::string>{client.public_key}));

  // Nothing configured: CURVE off. Half configured: an error, never plain text.
  EXPECT_FALSE(LoadClientKeys(KeyFiles{}, "client")->enabled());
  EXPECT_FALSE(LoadServerKeys(KeyFiles{})->enabled());
  KeyFiles half;
  half.server_key = keys + "/scheduler.key";
  EXPECT_EQ(LoadClientKeys(half, "client").status().code(), StatusCode::kInvalidArgument);
  KeyFiles half_server;
  half_server.secret_key = keys + "/scheduler.key_secret";
  EXPECT_EQ(LoadServerKeys(half_server).status().code(), StatusCode::kInvalidArgument);
  // An explicit file wins over the folder.
  KeyFiles over = files;
  over.secret_key = keys + "/scheduler.key_secret";
  EXPECT_EQ(LoadClientKeys(over, "client")->own.public_key, sched.public_key);
}

}  // namespace
}  // namespace fleetcal::curve
