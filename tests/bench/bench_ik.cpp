// IK side by side on the same chains and targets: our AV-arm DLS, our cost-function IK and
// orocos KDL (weighted damped least squares velocity solver in its joint-limited Newton-Raphson
// position loop). Each reports microseconds per solve, success rate and residuals; the ratio
// rows compare with KDL on the same targets and with the 40 ms control period.
#include <benchmark/benchmark.h>

#include <chrono>
#include <kdl/chain.hpp>
#include <kdl/chainfksolverpos_recursive.hpp>
#include <kdl/chainiksolverpos_nr_jl.hpp>
#include <kdl/chainiksolvervel_wdls.hpp>
#include <map>
#include <random>
#include <vector>

#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "ratio_reporter.hpp"

namespace {

using namespace avaloha::kin;

constexpr int kTargets = 200;
constexpr double kTickNs = 40e6;  // one control period at 25 Hz

struct Case {
  JointVector start;
  Pose target;
};

// near (teleoperation-like): a start around the working pose and a target up to 0.3 rad per joint
// away. anywhere: the home pose and a target drawn over the whole joint range.
enum CaseSet { kNear = 0, kAnywhere = 1 };
const char* case_name(int set) {
  return set == kNear ? "near" : "anywhere";
}

std::vector<Case> make_cases(const Chain& c, int set) {
  std::mt19937_64 rng(20261212);
  std::vector<Case> cases;
  const JointVector home = home_pose(*parse_arm(c.name()));
  for (int i = 0; i < kTargets; ++i) {
    JointVector s(c.dof()), t(c.dof());
    for (int j = 0; j < c.dof(); ++j) {
      // Starts around the working pose, where teleoperation runs.
      std::uniform_real_distribution<double> u(std::max(c.lower()[j], home[j] - 0.6),
                                               std::min(c.upper()[j], home[j] + 0.6));
      s[j] = u(rng);
    }
    if (set == kAnywhere) s = home;
    const double span = set == kNear ? 0.3 : 10.0;
    for (int j = 0; j < c.dof(); ++j) {
      std::uniform_real_distribution<double> u(std::max(c.lower()[j], s[j] - span),
                                               std::min(c.upper()[j], s[j] + span));
      t[j] = u(rng);
    }
    cases.push_back({s, c.fk(t, c.ee_frame())});
  }
  return cases;
}

KDL::Chain kdl_chain(const Chain& c) {
  const ChainSpec& spec = builtin_chain_spec(*parse_arm(c.name()));
  KDL::Chain k;
  for (int j = 0; j < c.dof(); ++j) {
    const auto& js = spec.joints[j];
    const KDL::Vector origin(js.anchor[0], js.anchor[1], js.anchor[2]);
    const KDL::Vector axis(js.axis[0], js.axis[1], js.axis[2]);
    k.addSegment(KDL::Segment(KDL::Joint(js.name, origin, axis, KDL::Joint::RotAxis),
                              KDL::Frame::Identity()));
  }
  const auto& f = spec.frames[spec.ee_frame];
  const KDL::Rotation r(f.rot[0], f.rot[1], f.rot[2], f.rot[3], f.rot[4], f.rot[5], f.rot[6],
                        f.rot[7], f.rot[8]);
  k.addSegment(KDL::Segment(KDL::Joint(KDL::Joint::None),
                            KDL::Frame(r, KDL::Vector(f.pos[0], f.pos[1], f.pos[2]))));
  return k;
}

struct Kdl {
  explicit Kdl(const Chain& c)
      : chain(kdl_chain(c)),
        qmin(c.dof()),
        qmax(c.dof()),
        fk(chain),
        vel(chain),
        pos(chain, qmin, qmax, fk, vel, 300, 1e-6) {
    for (int j = 0; j < c.dof(); ++j) {
      qmin(j) = c.lower()[j];
      qmax(j) = c.upper()[j];
    }
    pos.setJointLimits(qmin, qmax);
    vel.setLambda(0.01);  // sigma / (sigma^2 + lambda^2): the same damping as our 1e-4
  }
  KDL::Chain chain;
  KDL::JntArray qmin, qmax;
  KDL::ChainFkSolverPos_recursive fk;
  KDL::ChainIkSolverVel_wdls vel;
  KDL::ChainIkSolverPos_NR_JL pos;
};

KDL::Frame kdl_frame(const Pose& p) {
  return KDL::Frame(KDL::Rotation(p.rot(0, 0), p.rot(0, 1), p.rot(0, 2), p.rot(1, 0), p.rot(1, 1),
                                  p.rot(1, 2), p.rot(2, 0), p.rot(2, 1), p.rot(2, 2)),
                    KDL::Vector(p.pos.x(), p.pos.y(), p.pos.z()));
}

struct Tally {
  int ok = 0, n = 0;
  double pos_sum = 0, pos_max = 0, rot_max = 0;
  void add(const Pose& target, const Pose& got) {
    const double e = (target.pos - got.pos).norm(), r = rotation_error(target.rot, got.rot).norm();
    ++n;
    ok += e < 1e-3 && r < 0.01;
    pos_sum += e;
    pos_max = std::max(pos_max, e);
    rot_max = std::max(rot_max, r);
  }
  void report(benchmark::State& st) const {
    st.counters["success_pct"] = 100.0 * ok / n;
    st.counters["pos_mean_um"] = 1e6 * pos_sum / n;
    st.counters["pos_max_mm"] = 1e3 * pos_max;
    st.counters["rot_max_mrad"] = 1e3 * rot_max;
  }
};

// KDL's mean time per solve on an arm's cases, measured once and shared as the reference.
// Measured again each time a benchmark of ours runs, so that with repetitions spread over the
// run (random interleaving) ours and KDL are timed side by side, not minutes apart.
double kdl_ns(ArmId arm, int set) {
  const Chain c = Chain::builtin(arm);
  Kdl k(c);
  const auto cases = make_cases(c, set);
  KDL::JntArray q0(c.dof()), q(c.dof());
  double best = 1e300;
  for (int pass = 0; pass < 3; ++pass) {
    const auto t0 = std::chrono::steady_clock::now();
    for (const auto& cs : cases) {
      for (int j = 0; j < c.dof(); ++j)
        q0(j) = cs.start[j];
      k.pos.CartToJnt(q0, kdl_frame(cs.target), q);
    }
    const auto t1 = std::chrono::steady_clock::now();
    best = std::min(best, std::chrono::duration<double, std::nano>(t1 - t0).count() / kTargets);
  }
  return best;
}

void BM_KdlWdlsNrJl(benchmark::State& state) {
  const auto arm = static_cast<ArmId>(state.range(0));
  const int set = static_cast<int>(state.range(1));
  const Chain c = Chain::builtin(arm);
  Kdl k(c);
  const auto cases = make_cases(c, set);
  KDL::JntArray q0(c.dof()), q(c.dof());
  // The KDL chain must be our chain: same pose at the same joints.
  {
    KDL::Frame f;
    k.fk.JntToCart(q0, f);
    const Pose ours = c.fk(JointVector::Zero(c.dof()), c.ee_frame());
    if ((Eigen::Vector3d(f.p.x(), f.p.y(), f.p.z()) - ours.pos).norm() > 1e-12) {
      state.SkipWithError("KDL chain differs from ours");
      return;
    }
  }
  Tally tally;
  std::size_t i = 0;
  for (auto _ : state) {
    const Case& cs = cases[i++ % cases.size()];
    for (int j = 0; j < c.dof(); ++j)
      q0(j) = cs.start[j];
    k.pos.CartToJnt(q0, kdl_frame(cs.target), q);
    benchmark::DoNotOptimize(q.data.data());
    if (tally.n < kTargets) {
      JointVector out(c.dof());
      for (int j = 0; j < c.dof(); ++j)
        out[j] = q(j);
      tally.add(cs.target, c.fk(out, c.ee_frame()));
    }
  }
  tally.report(state);
  state.counters["ref_control_period_ns"] = kTickNs;
  state.SetLabel(std::string(arm_name(arm)) + " " + case_name(set));
}

template <class MakeSolver>
void run_ours(benchmark::State& state, ArmId arm, int set, int ticks, MakeSolver make) {
  const Chain c = Chain::builtin(arm);
  const auto solver = make(c);
  const auto cases = make_cases(c, set);
  JointVector out(c.dof());
  Tally tally;
  std::size_t i = 0;
  for (auto _ : state) {
    const Case& cs = cases[i++ % cases.size()];
    solve_ticks(solver, cs.target, cs.start, out, ticks);
    benchmark::DoNotOptimize(out.data());
    if (tally.n < kTargets) tally.add(cs.target, c.fk(out, c.ee_frame()));
  }
  tally.report(state);
  state.counters["ref_kdl_wdls_nr_jl_ns"] = kdl_ns(arm, set);
  state.counters["ref_control_period_ns"] = kTickNs;
  state.SetLabel(std::string(arm_name(arm)) + " " + case_name(set));
}

DlsParams dls_for(const Chain& c) {
  DlsParams p;
  if (c.dof() == 6) p.k_null.fill(0);
  return p;
}

// To convergence: up to 30 ticks of 10 iterations.
void BM_OursDls(benchmark::State& state) {
  run_ours(state, static_cast<ArmId>(state.range(0)), static_cast<int>(state.range(1)), 30,
           [](const Chain& c) { return DlsIk(c, dls_for(c)); });
}
void BM_OursGradIk(benchmark::State& state) {
  run_ours(state, static_cast<ArmId>(state.range(0)), static_cast<int>(state.range(1)), 100,
           [](const Chain& c) { return GradIk(c); });
}

// One control tick: what the loop pays per arm per period.
void BM_OursDlsOneTick(benchmark::State& state) {
  run_ours(state, ArmId::kMiddle, kNear, 1, [](const Chain& c) { return DlsIk(c); });
}
void BM_OursGradIkOneTick(benchmark::State& state) {
  run_ours(state, ArmId::kLeft, kNear, 1, [](const Chain& c) { return GradIk(c); });
}

void BM_Fk(benchmark::State& state) {
  const Chain c = Chain::builtin(ArmId::kMiddle);
  const JointVector q = home_pose(ArmId::kMiddle);
  Pose p;
  Jacobian j;
  for (auto _ : state) {
    c.fk_jacobian(q, c.ee_frame(), p, j);
    benchmark::DoNotOptimize(j.data());
  }
  state.counters["ref_control_period_ns"] = kTickNs;
}

constexpr int kLeft = static_cast<int>(ArmId::kLeft), kMiddle = static_cast<int>(ArmId::kMiddle);
BENCHMARK(BM_Fk);
BENCHMARK(BM_OursDls)
    ->ArgsProduct({{kMiddle, kLeft}, {kNear, kAnywhere}})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OursGradIk)->ArgsProduct({{kLeft}, {kNear, kAnywhere}})->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_KdlWdlsNrJl)
    ->ArgsProduct({{kMiddle, kLeft}, {kNear, kAnywhere}})
    ->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OursDlsOneTick)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_OursGradIkOneTick)->Unit(benchmark::kMicrosecond);

}  // namespace

AVALOHA_BENCHMARK_MAIN()
