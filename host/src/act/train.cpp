// ACT's training loop in libtorch: seeded batches of (state, frames, action chunk, padding),
// L1 + KL, AdamW with the backbone in its own group, gradient clipping, checkpoints and resume.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <random>
#include <stdexcept>

#include "hal/json_file.hpp"
#include "host/act/train.hpp"
#include "policy_impl.hpp"

namespace avaloha::act {

namespace fs = std::filesystem;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

std::string last_checkpoint(const std::string& out) {
  const fs::path dir = fs::path(out) / "checkpoints";
  if (!fs::is_directory(dir)) return "";
  std::string best;
  for (const auto& e : fs::directory_iterator(dir)) {
    const auto name = e.path().filename().string();
    // "last" is a link; ".000010.partial" a checkpoint being written (or cut off by a crash).
    if (name == "last" || name.front() == '.' ||
        !fs::exists(e.path() / "training_state" / "training_step.json"))
      continue;
    if (name > best) best = name;  // zero-padded step numbers sort as numbers
  }
  return best.empty() ? "" : (dir / best / "pretrained_model").string();
}

namespace {

struct Batch {
  torch::Tensor state, actions, is_pad;
  std::vector<torch::Tensor> images;
};

// Samples `batch` (episode, t) pairs from the step's own generator; targets are actions t..t+chunk
// (the last action repeated past the end and marked as padding, as LeRobot does).
Batch make_batch(const Dataset& d, const ActPolicy::Impl& p, int batch, std::mt19937_64& rng,
                 const torch::Device& device) {
  const auto& c = p.config;
  const int chunk = c.chunk_size;
  const std::size_t frame_bytes = static_cast<std::size_t>(d.height) * d.width * 3;
  std::vector<float> state(static_cast<std::size_t>(batch) * c.state_dim);
  std::vector<float> actions(static_cast<std::size_t>(batch) * chunk * c.action_dim);
  std::vector<std::uint8_t> pad(static_cast<std::size_t>(batch) * chunk);
  std::vector<std::vector<std::uint8_t>> frames(d.cameras.size(),
                                                std::vector<std::uint8_t>(batch * frame_bytes));
  std::uniform_int_distribution<std::size_t> pick_episode(0, d.episodes.size() - 1);
  for (int b = 0; b < batch; ++b) {
    const auto& e = d.episodes[pick_episode(rng)];
    std::uniform_int_distribution<std::int64_t> pick_t(0, e.length - 1);
    const auto t = pick_t(rng);
    std::copy_n(e.state.begin() + t * c.state_dim, c.state_dim, state.begin() + b * c.state_dim);
    for (int k = 0; k < chunk; ++k) {
      const auto src = std::min<std::int64_t>(t + k, e.length - 1);
      std::copy_n(e.action.begin() + src * c.action_dim, c.action_dim,
                  actions.begin() + (static_cast<std::size_t>(b) * chunk + k) * c.action_dim);
      pad[static_cast<std::size_t>(b) * chunk + k] = t + k >= e.length;
    }
    for (std::size_t cam = 0; cam < d.cameras.size(); ++cam)
      std::copy_n(e.frames[cam].begin() + static_cast<std::ptrdiff_t>(t * frame_bytes), frame_bytes,
                  frames[cam].begin() + static_cast<std::ptrdiff_t>(b * frame_bytes));
  }
  Batch out;
  out.state = ((torch::tensor(state).view({batch, c.state_dim}) - p.state_mean) /
               (p.state_std + p.stats.eps))
                  .to(device);
  out.actions = ((torch::tensor(actions).view({batch, chunk, c.action_dim}) - p.action_mean) /
                 (p.action_std + p.stats.eps))
                    .to(device);
  out.is_pad =
      torch::from_blob(pad.data(), {batch, chunk}, torch::kUInt8).to(torch::kBool).to(device);
  for (std::size_t cam = 0; cam < d.cameras.size(); ++cam) {
    auto img = torch::from_blob(frames[cam].data(), {batch, d.height, d.width, 3}, torch::kUInt8)
                   .permute({0, 3, 1, 2})
                   .to(torch::kFloat32)
                   .div(255.0);
    out.images.push_back(((img - p.image_mean[cam]) / (p.image_std[cam] + p.stats.eps)).to(device));
  }
  return out;
}

std::string step_dir(int step) {
  char b[16];
  std::snprintf(b, sizeof b, "%06d", step);
  return b;
}

}  // namespace

TrainResult train(ActPolicy& policy, const Dataset& data, const TrainOptions& o,
                  const std::function<void(const TrainProgress&)>& progress,
                  const std::atomic<bool>* stop) {
  if (data.episodes.empty()) throw std::runtime_error("train: the dataset has no episodes");
  if (o.steps <= 0 || o.batch <= 0)
    throw std::invalid_argument("train: steps and batch must be > 0");
  if (o.out.empty()) throw std::invalid_argument("train: needs an output folder");
  torch::set_num_threads(std::max(1, o.threads));
  torch::Device device(torch::kCPU);
  if (o.device == "cuda") {
    if (!torch::cuda::is_available())
      throw std::runtime_error(
          "train: --device cuda, but this libtorch has no CUDA device (Debian's is CPU-only; "
          "build against a CUDA libtorch)");
    device = torch::Device(torch::kCUDA);
  } else if (o.device != "cpu") {
    throw std::invalid_argument("train: device '" + o.device + "': use cpu or cuda");
  }
  int start = 0;
  std::string resume_from;
  if (o.resume) {
    resume_from = last_checkpoint(o.out);
    if (!resume_from.empty()) {
      policy = ActPolicy::load(resume_from);
      const auto sp =
          (fs::path(resume_from).parent_path() / "training_state" / "training_step.json").string();
      const auto sj = hal::read_json_file(sp, "training state");
      if (!sj.contains("step"))
        throw hal::JsonFileError(sp + ": no \"step\" (the checkpoint is not whole; move it away)");
      start = static_cast<int>(hal::int_field(sj, "step", 0, 0, 1'000'000'000, sp));
    }
  }
  auto& p = policy.impl();
  const auto& c = p.config;
  // The data must be what the policy was built for.
  if (data.state_dim != c.state_dim || data.action_dim != c.action_dim)
    throw std::runtime_error("train: the dataset has " + std::to_string(data.state_dim) +
                             " joints, the policy " + std::to_string(c.state_dim) +
                             " (3-arm data is 21, the 2-arm re-render 14)");
  if (data.cameras != c.cameras || data.height != c.image_height || data.width != c.image_width)
    throw std::runtime_error("train: the dataset's cameras or image size differ from the policy's");
  p.model->to(device);
  p.invalidate_plan();  // the weights are about to change
  p.model->train();
  std::vector<torch::Tensor> backbone, rest;
  for (const auto& np : p.model->named_parameters()) {
    if (!np.value().defined() || !np.value().requires_grad()) continue;
    (np.key().rfind("backbone.", 0) == 0 ? backbone : rest).push_back(np.value());
  }
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(rest, std::make_unique<torch::optim::AdamWOptions>(
                                torch::optim::AdamWOptions(c.lr).weight_decay(c.weight_decay)));
  groups.emplace_back(backbone,
                      std::make_unique<torch::optim::AdamWOptions>(
                          torch::optim::AdamWOptions(c.lr_backbone).weight_decay(c.weight_decay)));
  torch::optim::AdamW optimizer(std::move(groups),
                                torch::optim::AdamWOptions(c.lr).weight_decay(c.weight_decay));
  if (!resume_from.empty()) {
    const auto opt_path = fs::path(resume_from).parent_path() / "training_state" / "optimizer.pt";
    torch::load(optimizer, opt_path.string());
  }
  std::vector<torch::Tensor> all_params = rest;
  all_params.insert(all_params.end(), backbone.begin(), backbone.end());

  TrainResult result;
  result.first_step = start;
  // Written whole under a hidden name and renamed: a checkpoint folder that has its name is
  // complete, whatever stopped the writing (a full disk, a kill).
  auto save = [&](int step) {
    const auto checkpoints = fs::path(o.out) / "checkpoints";
    const auto dir = checkpoints / step_dir(step);
    const auto partial = checkpoints / ("." + step_dir(step) + ".partial");
    std::error_code ec;
    fs::remove_all(partial, ec);
    p.model->to(torch::kCPU);
    p.model->eval();
    try {
      policy.save((partial / "pretrained_model").string());
      fs::create_directories(partial / "training_state");
      torch::save(optimizer, (partial / "training_state" / "optimizer.pt").string());
      std::ofstream step_file(partial / "training_state" / "training_step.json");
      step_file << json({{"step", step}, {"seed", o.seed}}).dump() << "\n";
      step_file.close();
      if (!step_file) throw std::runtime_error("training_step.json: write failed");
      fs::remove_all(dir);
      fs::rename(partial, dir);
    } catch (const std::exception& e) {
      fs::remove_all(partial, ec);
      std::string why = e.what();
      why = why.substr(0, why.find('\n'));  // libtorch appends a backtrace
      throw std::runtime_error("checkpoint " + step_dir(step) + " could not be written in " +
                               checkpoints.string() + " (disk full?): " + why +
                               "; the checkpoints before it are whole (--resume starts from the "
                               "last of them)");
    }
    const auto last = checkpoints / "last";
    fs::remove(last, ec);
    fs::create_directory_symlink(step_dir(step), last, ec);
    p.model->to(device);
    p.model->train();
    result.checkpoint = (dir / "pretrained_model").string();
  };

  const auto t0 = Clock::now();
  double window_loss = 0, window_l1 = 0, window_kl = 0;
  int window = 0;
  int step = start;
  while (step < o.steps) {
    if (stop && stop->load()) {
      result.stopped = true;
      break;
    }
    // Each step draws from its own (seed, step) generators: resume repeats the same sequence.
    std::mt19937_64 rng(o.seed * 0x9E3779B97F4A7C15ULL + static_cast<std::uint64_t>(step));
    torch::manual_seed(o.seed * 1000003ULL + static_cast<std::uint64_t>(step));
    const auto batch = make_batch(data, p, o.batch, rng, device);
    const auto out = p.model->forward(batch.state, batch.images, batch.actions, batch.is_pad);
    const auto loss = detail::act_loss(out, batch.actions, batch.is_pad, c.kl_weight);
    optimizer.zero_grad();
    loss.total.backward();
    if (o.grad_clip > 0) torch::nn::utils::clip_grad_norm_(all_params, o.grad_clip);
    optimizer.step();
    ++step;
    window_loss += loss.total.item<double>();
    window_l1 += loss.l1.item<double>();
    window_kl += loss.kl.item<double>();
    ++window;
    const bool log = step % std::max(1, o.log_every) == 0 || step == o.steps;
    if (log) {
      const double s = std::chrono::duration<double>(Clock::now() - t0).count();
      const double rate = (step - start) / std::max(s, 1e-9);
      result.loss = window_loss / window;
      result.l1 = window_l1 / window;
      if (progress)
        progress({step, o.steps, result.loss, result.l1, window_kl / window, rate, rate * o.batch,
                  (o.steps - step) / std::max(rate, 1e-9)});
      window_loss = window_l1 = window_kl = 0;
      window = 0;
    }
    if (o.checkpoint_every > 0 && step % o.checkpoint_every == 0 && step != o.steps) save(step);
  }
  if (step > start || result.checkpoint.empty()) save(step);
  const double s = std::chrono::duration<double>(Clock::now() - t0).count();
  result.last_step = step;
  result.step_ms = step > start ? 1e3 * s / (step - start) : 0.0;
  p.model->to(torch::kCPU);
  p.model->eval();
  return result;
}

}  // namespace avaloha::act
