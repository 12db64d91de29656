// The TFRecord reader on its own (the importer's tests cover truncation and
// flipped bytes through ImportWaymoSegment): records read back exactly, and a
// length field whose checksum is right but which points past the end of the
// input is DataLoss naming the record, without sizing a buffer by it (seen
// while writing fuzz/tfrecord_fuzz.cc: up to 2 GiB zero-filled per corrupt
// header before the read found the file short).
#include <gtest/gtest.h>

#include <cstring>

#include "jobs/data/tfrecord.h"

namespace fleetcal::data {
namespace {

TEST(TFRecordTest, RecordsReadBackExactlyThenCleanEnd) {
  const std::string a = "first", b(70'000, 'x'), c;
  auto r = TFRecordReader::FromBytes(EncodeTFRecord(a) + EncodeTFRecord(b) + EncodeTFRecord(c), "t");
  std::string rec;
  for (const std::string* want : {&a, &b, &c}) {
    auto more = r->Next(&rec);
    ASSERT_TRUE(more.ok()) << more.status();
    ASSERT_TRUE(*more);
    EXPECT_EQ(rec, *want);
  }
  auto end = r->Next(&rec);
  ASSERT_TRUE(end.ok());
  EXPECT_FALSE(*end);
  EXPECT_EQ(r->records_read(), 3);
}

TEST(TFRecordTest, LengthPastTheEndWithAValidChecksumIsDataLoss) {
  std::string file = EncodeTFRecord("ok") + EncodeTFRecord("second record");
  // Record 1's length becomes 1 GiB, and its length CRC is recomputed.
  const size_t at = 16 + 2;
  const uint64_t length = 1ULL << 30;
  for (int i = 0; i < 8; ++i) file[at + i] = static_cast<char>((length >> (8 * i)) & 0xFF);
  const uint32_t crc = MaskCrc(Crc32c(file.data() + at, 8));
  for (int i = 0; i < 4; ++i) file[at + 8 + i] = static_cast<char>((crc >> (8 * i)) & 0xFF);
  auto r = TFRecordReader::FromBytes(file, "seg.tfrecord");
  std::string rec;
  ASSERT_TRUE(r->Next(&rec).ok());
  EXPECT_EQ(rec, "ok");
  auto bad = r->Next(&rec);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(bad.status().message().find("seg.tfrecord: record 1"), std::string::npos) << bad.status();
  EXPECT_NE(bad.status().message().find("truncated"), std::string::npos) << bad.status();
  EXPECT_LT(rec.capacity(), size_t{1} << 20);  // nothing was sized by the corrupt length
}

TEST(TFRecordTest, OpenNamesAMissingFile) {
  auto r = TFRecordReader::Open("/nonexistent/seg.tfrecord");
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("seg.tfrecord"), std::string::npos);
}

}  // namespace
}  // namespace fleetcal::data
