// The spec a worker's handler receives: the job's own fields, the run's
// config (stored once per run, not per job) and, for a dependent job, its
// inputs. What each handler sees is written out whole here.
#include <mutex>

#include "scheduler/loop_test_fixture.h"

namespace fleetcal::scheduler {
namespace {

class AssignSpecTest : public LoopTest {
 protected:
  // Records each job's spec as its handler receives it.
  void RegisterRecorders(HandlerRegistry* reg) {
    reg->Register("probe_calibrate", [this](const JobSpec& spec, JobContext& ctx) -> StatusOr<JobResult> {
      Record(spec);
      const std::string path = ctx.scratch_dir() + "/adapter.safetensors";
      std::ofstream(path, std::ios::binary) << "adapter of " << spec.job;
      JobResult r;
      r.artifacts.push_back({"adapter", "adapter.safetensors", "", path, spec.scenes});
      return r;
    });
    reg->Register("probe_evaluate", [this](const JobSpec& spec, JobContext&) -> StatusOr<JobResult> {
      Record(spec);
      return JobResult{};
    });
  }
  void Record(const JobSpec& spec) {
    std::lock_guard<std::mutex> l(mu_);
    seen_[spec.job] = spec.spec;
  }
  std::map<std::string, json> Seen() {
    std::lock_guard<std::mutex> l(mu_);
    return seen_;
  }

  std::mutex mu_;
  std::map<std::string, json> seen_;
};

TEST_F(AssignSpecTest, EachHandlerReceivesItsOwnFieldsTheRunsConfigAndItsInputs) {
  HandlerRegistry reg;
  RegisterRecorders(&reg);
  StartWorker(&reg);
  const json config = {{"sleep_ms", 1}, {"nested", {{"lr", 1e-07}, {"keep", 0.3}}}};
  json segs = json::array({{{"scene", "s0"}, {"path", "/x/0"}}, {{"scene", "s1"}, {"path", "/x/1"}}});
  auto r = Ask(protocol::Type::kSubmit,
               {{"segments", segs},
                {"config", config},
                {"kinds", {{"calibrate", "probe_calibrate"}, {"evaluate", "probe_evaluate"}}}});
  ASSERT_TRUE(r.ok()) << r.status();
  const std::string run = r->body["run"].get<std::string>();
  EXPECT_EQ(WaitRun(run)["state"], "succeeded");

  const auto seen = Seen();
  ASSERT_EQ(seen.size(), 4u);
  for (int i = 0; i < 2; ++i) {
    const std::string cal = run + ".c000" + std::to_string(i);
    const std::string ev = run + ".e000" + std::to_string(i);
    ASSERT_TRUE(seen.count(cal) && seen.count(ev)) << json(seen).dump();
    EXPECT_EQ(seen.at(cal),
              json({{"run", run}, {"segments", json::array({segs[i]})}, {"config", config}}));
    // The inputs (the calibrate job's adapter, fetched by the worker) vary
    // with the store; every other field is fixed.
    json eval = seen.at(ev);
    ASSERT_TRUE(eval.contains("inputs")) << eval.dump();
    const json adapter = eval["inputs"]["adapter"];
    eval.erase("inputs");
    EXPECT_EQ(eval, json({{"run", run},
                          {"segments", json::array({segs[i]})},
                          {"calibrate_job", cal},
                          {"config", config}}));
    EXPECT_EQ(adapter["job"], cal) << adapter.dump();
    EXPECT_EQ(adapter["name"], "adapter.safetensors");
    EXPECT_EQ(adapter["bytes"], std::string("adapter of " + cal).size());
    EXPECT_TRUE(adapter["artifact"].is_number_integer()) << adapter.dump();
    EXPECT_TRUE(adapter.contains("path")) << adapter.dump();
  }

  // The store holds the config once: the jobs' stored specs have none.
  storage::StoreOptions so;
  so.path = options_.db;
  so.read_only = true;
  auto store = storage::Store::Open(so);
  ASSERT_TRUE(store.ok()) << store.status();
  auto stored = (*store)->ListJobs(run, storage::RunConfigInSpec::kLeftOut);
  ASSERT_TRUE(stored.ok()) << stored.status();
  ASSERT_EQ(stored->size(), 4u);
  for (const auto& j : *stored) {
    EXPECT_TRUE(j.spec_has_run_config) << j.id;
    EXPECT_FALSE(j.spec.contains("config")) << j.id << " " << j.spec.dump();
  }
  EXPECT_EQ((*store)->GetRun(run)->config, config);
}

}  // namespace
}  // namespace fleetcal::scheduler
