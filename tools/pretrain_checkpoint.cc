#include "tools/pretrain_checkpoint.h"

#include <filesystem>
#include <map>

#include <nlohmann/json.hpp>

#include "common/fs.h"

namespace fleetcal::tools {

namespace fs = std::filesystem;
using nlohmann::json;

Status SaveRun(model::Dust3rImpl& net, train::CompletionHeadImpl* head, torch::optim::AdamW& opt,
               const PretrainOptions& o, int step, double seconds, const torch::Device& device) {
  CheckpointFiles f(o.out);
  if (auto parent = fs::path(o.out).parent_path(); !parent.empty()) RETURN_IF_ERROR(MakeDirs(parent.string()));
  net.to(torch::kCPU);
  // fleetcal_conf_alpha: the jobs fine-tune with the alpha the model learnt
  // its confidence under (jobs::BaseModel::conf_alpha).
  std::map<std::string, std::string> meta = {{"fleetcal_pretrain_steps", std::to_string(step)},
                                             {"fleetcal_pretrain_command", CommandLine(o)},
                                             {"fleetcal_conf_alpha", std::to_string(o.conf_alpha)}};
  Status st = model::SaveCheckpoint(net, f.weights + ".tmp", meta);
  if (st.ok()) st = SaveArchive(opt, f.optimizer + ".tmp").WithContext("optimizer state");
  if (st.ok() && head) st = SaveArchive(*head, f.completion_head + ".tmp").WithContext("completion head");
  net.to(device);
  RETURN_IF_ERROR(st);
  json state = {{"step", step}, {"steps", o.steps}, {"seconds", seconds}, {"seed", o.seed}, {"command", CommandLine(o)}};
  RETURN_IF_ERROR(WriteFileAtomic(f.config, net.config().ToJson() + "\n"));
  std::error_code ec;
  std::vector<std::string> written = {f.weights, f.optimizer};
  if (head) written.push_back(f.completion_head);
  for (const auto& name : written) {
    fs::rename(name + ".tmp", name, ec);
    if (ec) return Internal("checkpoint: rename " + name + ".tmp: " + ec.message());
  }
  // The step last: a state file always names weights at least that far on.
  return WriteFileAtomic(f.state, state.dump(2) + "\n");
}

StatusOr<ResumeState> ReadResumeState(const PretrainOptions& o) {
  CheckpointFiles f(o.out);
  ASSIGN_OR_RETURN(std::string text, ReadFile(f.state));
  json j = json::parse(text, nullptr, false);
  if (!j.is_object() || !j.contains("step") || !j["step"].is_number_integer())
    return InvalidArgument(f.state + ": not a pretraining state (no integer \"step\")");
  ResumeState r;
  r.step = j["step"].get<int>();
  r.seconds = j.value("seconds", 0.0);
  return r;
}

}  // namespace fleetcal::tools
