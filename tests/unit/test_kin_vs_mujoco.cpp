// host/kin against MuJoCo's own kinematics of the model the chains were generated from.
#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <random>

#include "host/kin/chain.hpp"
#include "host/kin/ik.hpp"
#include "sim/world.hpp"
#include "support/random_joints.hpp"

namespace avaloha::kin {
namespace {

constexpr ArmId kArms[] = {ArmId::kLeft, ArmId::kRight, ArmId::kMiddle};

using testing::random_q;

TEST(HomePose, IsTheSimulationsHome) {
  const JointVector arm = home_pose(ArmId::kLeft), av = home_pose(ArmId::kMiddle);
  for (int j = 0; j < 6; ++j)
    EXPECT_EQ(arm[j], sim::kArmHome[j]);
  for (int j = 0; j < 7; ++j)
    EXPECT_EQ(av[j], sim::kAvHome[j]);
  const DlsParams p;
  for (int j = 0; j < 7; ++j)
    EXPECT_EQ(p.q_rest[j], sim::kAvHome[j]);
}

class KinVsMujoco : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sim::install_mujoco_handlers();
    world_ = new sim::World("peg_insertion");
  }
  static void TearDownTestSuite() {
    delete world_;
    world_ = nullptr;
  }
  static sim::World* world_;
};
sim::World* KinVsMujoco::world_ = nullptr;

TEST_F(KinVsMujoco, FkAndJacobiansMatchMujocoOnThousandRandomConfigurationsPerArm) {
  const mjModel* m = world_->model();
  mjData* d = mj_makeData(m);
  std::vector<mjtNum> jacp(3 * m->nv), jacr(3 * m->nv);
  std::mt19937_64 rng(20261212);
  for (ArmId arm : kArms) {
    const Chain chain = Chain::builtin(arm);
    std::vector<int> qadr, dadr;
    for (int j = 0; j < chain.dof(); ++j) {
      const int id = mj_name2id(m, mjOBJ_JOINT, std::string(chain.joint_name(j)).c_str());
      ASSERT_GE(id, 0) << chain.joint_name(j);
      qadr.push_back(m->jnt_qposadr[id]);
      dadr.push_back(m->jnt_dofadr[id]);
    }
    double worst_pos = 0, worst_rot = 0, worst_jac = 0;
    for (int trial = 0; trial < 1000; ++trial) {
      mj_resetData(m, d);
      const JointVector q = random_q(chain, rng);
      for (int j = 0; j < chain.dof(); ++j)
        d->qpos[qadr[j]] = q[j];
      mj_kinematics(m, d);
      mj_comPos(m, d);
      mj_camlight(m, d);
      for (int f = 0; f < chain.frame_count(); ++f) {
        const std::string name(chain.frame_name(f));
        const bool camera = chain.frame_kind(f) == FrameKind::kCamera;
        const int id = mj_name2id(m, camera ? mjOBJ_CAMERA : mjOBJ_SITE, name.c_str());
        ASSERT_GE(id, 0) << name;
        const mjtNum* xpos = camera ? d->cam_xpos + 3 * id : d->site_xpos + 3 * id;
        const mjtNum* xmat = camera ? d->cam_xmat + 9 * id : d->site_xmat + 9 * id;
        if (camera)
          mj_jac(m, d, jacp.data(), jacr.data(), xpos, m->cam_bodyid[id]);
        else
          mj_jacSite(m, d, jacp.data(), jacr.data(), id);
        Pose pose;
        Jacobian jac;
        chain.fk_jacobian(q, f, pose, jac);
        const Pose plain = chain.fk(q, f);
        EXPECT_LT((plain.pos - pose.pos).norm(), 1e-15);
        for (int r = 0; r < 3; ++r) {
          worst_pos = std::max(worst_pos, std::abs(pose.pos[r] - xpos[r]));
          for (int c = 0; c < 3; ++c)
            worst_rot = std::max(worst_rot, std::abs(pose.rot(r, c) - xmat[3 * r + c]));
          for (int j = 0; j < chain.dof(); ++j) {
            worst_jac = std::max(worst_jac, std::abs(jac(r, j) - jacp[r * m->nv + dadr[j]]));
            worst_jac = std::max(worst_jac, std::abs(jac(3 + r, j) - jacr[r * m->nv + dadr[j]]));
          }
        }
      }
    }
    EXPECT_LT(worst_pos, 1e-9) << arm_name(arm);
    EXPECT_LT(worst_rot, 1e-9) << arm_name(arm);
    EXPECT_LT(worst_jac, 1e-9) << arm_name(arm);
  }
  mj_deleteData(d);
}

TEST_F(KinVsMujoco, ChainLimitsAreTheModelsJointRanges) {
  const mjModel* m = world_->model();
  for (ArmId arm : kArms) {
    const Chain chain = Chain::builtin(arm);
    for (int j = 0; j < chain.dof(); ++j) {
      const int id = mj_name2id(m, mjOBJ_JOINT, std::string(chain.joint_name(j)).c_str());
      EXPECT_EQ(chain.lower()[j], m->jnt_range[2 * id]);
      EXPECT_EQ(chain.upper()[j], m->jnt_range[2 * id + 1]);
    }
  }
}

}  // namespace
}  // namespace avaloha::kin
