// ACT's training loop in libtorch: seeded batches of (state, frames, action chunk, padding),
// L1 + KL, AdamW with the backbone in its own group, gradient clipping, checkpoints and resume.
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <optional>
#include <random>
#include <stdexcept>

#ifdef USE_C10D_GLOO
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#endif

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
  torch::Tensor state, actions, is_pad, weight;
  std::vector<torch::Tensor> images;
  double valid_global = 0;  // the L1 weight of the whole global batch's steps (1 a plain step)
};

// Where samples start, from the labels option: every episode and tick, unless an episode's ticks
// are not all targets (kOperator on an episode with intervention flags: its operator's ticks).
struct Sampling {
  Labels labels = Labels::kOperator;
  float policy_weight = 0.1f;
  std::vector<std::size_t> episodes;              // that have a target tick
  std::vector<std::vector<std::int64_t>> starts;  // per episode; empty: every tick
  float weight(const Episode& e, std::int64_t t) const noexcept {
    if (e.intervention.empty() || e.intervention[static_cast<std::size_t>(t)]) return 1.0f;
    return labels == Labels::kAll ? 1.0f : labels == Labels::kWeighted ? policy_weight : 0.0f;
  }
};

Sampling make_sampling(const Dataset& d, const TrainOptions& o) {
  Sampling s;
  s.labels = o.labels;
  s.policy_weight = static_cast<float>(o.policy_weight);
  s.starts.resize(d.episodes.size());
  for (std::size_t i = 0; i < d.episodes.size(); ++i) {
    const Episode& e = d.episodes[i];
    if (o.labels == Labels::kOperator && !e.intervention.empty()) {
      for (std::int64_t t = 0; t < e.length; ++t)
        if (e.intervention[static_cast<std::size_t>(t)]) s.starts[i].push_back(t);
      if (s.starts[i].empty()) continue;  // the policy's alone: nothing to learn from it
    }
    s.episodes.push_back(i);
  }
  if (s.episodes.empty())
    throw std::invalid_argument(
        "no episode of the dataset has a tick an operator or the demonstrator commanded; "
        "train on every tick with --labels all, or add demonstrations");
  return s;
}

// Samples `global` (episode, t) pairs from the step's own generator and keeps rows [first, first
// + batch) (every rank draws them all, so the global batch is the same whatever the ranks);
// targets are actions t..t+chunk (the last action repeated past the end and marked as padding,
// as LeRobot does; so is a row that is no target under the labels option).
Batch make_batch(const Dataset& d, const Sampling& sampling, const ActPolicy::Impl& p, int global,
                 int first, int batch, std::mt19937_64& rng, const torch::Device& device) {
  const auto& c = p.config;
  const int chunk = c.chunk_size;
  Batch out;
  const std::size_t frame_bytes = static_cast<std::size_t>(d.height) * d.width * 3;
  std::vector<float> state(static_cast<std::size_t>(batch) * c.state_dim);
  std::vector<float> actions(static_cast<std::size_t>(batch) * chunk * c.action_dim);
  std::vector<std::uint8_t> pad(static_cast<std::size_t>(batch) * chunk);
  std::vector<float> weight(static_cast<std::size_t>(batch) * chunk);
  std::vector<std::vector<std::uint8_t>> frames(d.cameras.size(),
                                                std::vector<std::uint8_t>(batch * frame_bytes));
  std::uniform_int_distribution<std::size_t> pick_episode(0, sampling.episodes.size() - 1);
  for (int g = 0; g < global; ++g) {
    const std::size_t ei = sampling.episodes[pick_episode(rng)];
    const auto& e = d.episodes[ei];
    const auto& starts = sampling.starts[ei];
    std::int64_t t = 0;
    if (starts.empty()) {
      std::uniform_int_distribution<std::int64_t> pick_t(0, e.length - 1);
      t = pick_t(rng);
    } else {
      std::uniform_int_distribution<std::size_t> pick_k(0, starts.size() - 1);
      t = starts[pick_k(rng)];
    }
    const int b = g - first;
    for (int k = 0; k < chunk; ++k) {
      const float w = t + k < e.length ? sampling.weight(e, t + k) : 0.0f;
      out.valid_global += w;
      if (b < 0 || b >= batch) continue;
      const auto src = std::min<std::int64_t>(t + k, e.length - 1);
      std::copy_n(e.action.begin() + src * c.action_dim, c.action_dim,
                  actions.begin() + (static_cast<std::size_t>(b) * chunk + k) * c.action_dim);
      pad[static_cast<std::size_t>(b) * chunk + k] = w == 0.0f;
      weight[static_cast<std::size_t>(b) * chunk + k] = w;
    }
    if (b < 0 || b >= batch) continue;
    std::copy_n(e.state.begin() + t * c.state_dim, c.state_dim, state.begin() + b * c.state_dim);
    for (std::size_t cam = 0; cam < d.cameras.size(); ++cam)
      std::copy_n(e.frames[cam].begin() + static_cast<std::ptrdiff_t>(t * frame_bytes), frame_bytes,
                  frames[cam].begin() + static_cast<std::ptrdiff_t>(b * frame_bytes));
  }
  out.weight = torch::tensor(weight).view({batch, chunk}).to(device);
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

// Sums tensors over the ranks (in place); nothing with one rank.
struct Collective {
#ifdef USE_C10D_GLOO
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroup> pg;
#endif
  int world = 1;
  void sum(std::vector<torch::Tensor>& tensors) {
    if (world == 1) return;
#ifdef USE_C10D_GLOO
    pg->allreduce(tensors)->wait();
#endif
  }
  void max(std::vector<torch::Tensor>& tensors) {
    if (world == 1) return;
#ifdef USE_C10D_GLOO
    c10d::AllreduceOptions o;
    o.reduceOp = c10d::ReduceOp::MAX;
    pg->allreduce(tensors, o)->wait();
#endif
  }
};

Collective connect(const TrainOptions& o) {
  Collective c;
  c.world = o.world;
  if (o.world == 1) return c;
#ifdef USE_C10D_GLOO
  c10d::TCPStoreOptions so;
  so.port = static_cast<std::uint16_t>(o.master_port);
  so.isServer = o.rank == 0;
  so.numWorkers = static_cast<std::size_t>(o.world);
  so.timeout = std::chrono::minutes(5);
  c.store = c10::make_intrusive<c10d::TCPStore>(o.master_addr, so);
  auto opts = c10d::ProcessGroupGloo::Options::create(std::chrono::minutes(30));
  opts->devices.push_back(o.master_addr == "127.0.0.1" || o.master_addr == "localhost"
                              ? c10d::ProcessGroupGloo::createDeviceForHostname("127.0.0.1")
                              : c10d::ProcessGroupGloo::createDefaultDevice());
  c.pg = c10::make_intrusive<c10d::ProcessGroupGloo>(c.store, o.rank, o.world, opts);
#else
  throw std::runtime_error(
      "train: " + std::to_string(o.world) +
      " ranks asked for, but this libtorch was built without c10d's Gloo backend");
#endif
  return c;
}

// The optimizer's state into memory first, then to the file with checked writes: libtorch's
// file writer throws from its destructor when a write fails (a full disk), which ends the
// process in std::terminate instead of reaching our error.
void write_optimizer(torch::optim::Optimizer& optimizer, const fs::path& path) {
  torch::serialize::OutputArchive archive;
  optimizer.save(archive);
  std::string bytes;
  archive.save_to([&bytes](const void* data, std::size_t n) {
    bytes.append(static_cast<const char*>(data), n);
    return n;
  });
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  f.close();
  if (!f) throw std::runtime_error(path.filename().string() + ": write failed");
}

std::string step_dir(int step) {
  char b[16];
  std::snprintf(b, sizeof b, "%06d", step);
  return b;
}

}  // namespace

void ranks_from_environment(TrainOptions& o) {
  auto number = [](const char* name, int lo, int hi) -> std::optional<int> {
    const char* v = std::getenv(name);
    if (v == nullptr || *v == '\0') return std::nullopt;
    char* end = nullptr;
    const long n = std::strtol(v, &end, 10);
    if (*end != '\0' || n < lo || n > hi)
      throw std::invalid_argument(std::string(name) + "=" + v + ": must be a whole number in " +
                                  std::to_string(lo) + ".." + std::to_string(hi));
    return static_cast<int>(n);
  };
  auto world = number("WORLD_SIZE", 1, 4096);
  auto rank = number("RANK", 0, 4095);
  if (!world) {  // srun
    world = number("SLURM_NTASKS", 1, 4096);
    rank = number("SLURM_PROCID", 0, 4095);
  }
  o.world = world.value_or(1);
  o.rank = rank.value_or(0);
  if (o.rank >= o.world)
    throw std::invalid_argument("rank " + std::to_string(o.rank) + " of a world of " +
                                std::to_string(o.world));
  if (const char* a = std::getenv("MASTER_ADDR"); a && *a) o.master_addr = a;
  if (const auto p = number("MASTER_PORT", 1, 65535)) o.master_port = *p;
}

TrainResult train(ActPolicy& policy, const Dataset& data, const TrainOptions& o,
                  const std::function<void(const TrainProgress&)>& progress,
                  const std::atomic<bool>* stop) {
  if (data.episodes.empty()) throw std::runtime_error("train: the dataset has no episodes");
  if (o.steps <= 0 || o.batch <= 0)
    throw std::invalid_argument("train: steps and batch must be > 0");
  if (o.out.empty()) throw std::invalid_argument("train: needs an output folder");
  if (o.world < 1 || o.rank < 0 || o.rank >= o.world || o.batch % o.world != 0)
    throw std::invalid_argument("train: " + std::to_string(o.world) +
                                " ranks must divide the batch of " + std::to_string(o.batch) +
                                " (each rank computes batch / ranks of the same global batch)");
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
    try {
      torch::load(optimizer, opt_path.string());
    } catch (const std::exception& e) {
      std::string why = e.what();
      why = why.substr(0, why.find('\n'));  // libtorch appends a backtrace
      throw std::runtime_error("cannot resume from " + resume_from + ": " + opt_path.string() +
                               " is damaged or not an optimizer state (" + why +
                               "); resume from an earlier checkpoint, or train afresh");
    }
  }
  std::vector<torch::Tensor> all_params = rest;
  all_params.insert(all_params.end(), backbone.begin(), backbone.end());

  TrainResult result;
  result.first_step = start;
  // Written whole under a hidden name and renamed: a checkpoint folder that has its name is
  // complete, whatever stopped the writing (a full disk, a kill).
  auto save = [&](int step) {
    if (o.rank != 0) return;  // one writer; every rank holds the same weights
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
      write_optimizer(optimizer, partial / "training_state" / "optimizer.pt");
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

  const Sampling sampling = make_sampling(data, o);
  auto collective = connect(o);
  const int share = o.batch / o.world, first = o.rank * share;
  const auto t0 = Clock::now();
  double window_loss = 0, window_l1 = 0, window_kl = 0;
  int window = 0;
  int step = start;
  while (step < o.steps) {
    // Every rank stops at the same step (a Ctrl-C that reached one of them is everyone's).
    std::vector<torch::Tensor> stopping = {torch::full({1}, stop && stop->load() ? 1.0f : 0.0f)};
    collective.max(stopping);
    if (stopping[0].item<float>() > 0) {
      result.stopped = true;
      break;
    }
    // Each step draws from its own (seed, step) generators: resume repeats the same sequence.
    std::mt19937_64 rng(o.seed * 0x9E3779B97F4A7C15ULL + static_cast<std::uint64_t>(step));
    torch::manual_seed(o.seed * 1000003ULL + static_cast<std::uint64_t>(step));
    // The CVAE's draw for the whole global batch, so a rank's rows are the 1-rank run's rows.
    const auto noise = torch::randn({o.batch, c.latent_dim}).narrow(0, first, share);
    const auto batch = make_batch(data, sampling, p, o.batch, first, share, rng, device);
    const auto out =
        p.model->forward(batch.state, batch.images, batch.actions, batch.is_pad, noise);
    auto loss = detail::act_loss(out, batch.actions, batch.is_pad, c.kl_weight, batch.weight);
    if (o.world > 1) {
      // This rank's share of the global loss (L1 over the global batch's valid steps, KL's mean
      // over the global batch): summed over the ranks, the gradients are the global batch's.
      const double valid = batch.weight.sum().item<double>();
      const double l1_share =
          std::max(valid * c.action_dim, 1.0) / std::max(batch.valid_global * c.action_dim, 1.0);
      loss.l1 = loss.l1 * l1_share;
      loss.kl = loss.kl * (static_cast<double>(share) / o.batch);
      loss.total = loss.l1 + c.kl_weight * loss.kl;
    }
    optimizer.zero_grad();
    loss.total.backward();
    if (o.world > 1) {
      std::vector<torch::Tensor> grads;
      for (auto& prm : all_params)
        if (prm.grad().defined()) grads.push_back(prm.grad().view(-1));
      std::vector<torch::Tensor> flat = {torch::cat(grads)};
      collective.sum(flat);
      std::int64_t at = 0;
      for (auto& g : grads) {
        g.copy_(flat[0].narrow(0, at, g.numel()));
        at += g.numel();
      }
    }
    if (o.grad_clip > 0) torch::nn::utils::clip_grad_norm_(all_params, o.grad_clip);
    optimizer.step();
    ++step;
    std::vector<torch::Tensor> values = {
        torch::stack({loss.total.detach(), loss.l1.detach(), loss.kl.detach()}).to(torch::kCPU)};
    collective.sum(values);  // the global batch's loss on every rank
    window_loss += values[0][0].item<double>();
    window_l1 += values[0][1].item<double>();
    window_kl += values[0][2].item<double>();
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
