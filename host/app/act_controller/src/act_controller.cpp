// The act controller of a run config: the checkpoint's policy, fed by the backend's arms and
// cameras, on its own inference thread (host/act/policy_controller.hpp).
#include "app/act_controller.hpp"

#include "app/controller_registry.hpp"
#include "host/act/policy.hpp"
#include "host/act/policy_controller.hpp"

namespace avaloha::app {

void register_act_controller() {
  register_controller(
      ControllerType::kAct,
      [](const ControllerContext& ctx,
         std::vector<std::shared_ptr<void>>& keep) -> std::unique_ptr<host::Controller> {
        const ControllerConfig& c = ctx.config;
        auto policy = std::make_shared<act::ActPolicy>(act::ActPolicy::load(c.checkpoint));
        if (c.temporal_ensemble)
          policy->set_execution(1, *c.temporal_ensemble);
        else if (c.n_action_steps > 0)
          policy->set_execution(c.n_action_steps, std::nullopt);
        std::vector<std::string> cams;
        for (hal::Camera* cam : ctx.backend.cameras)
          cams.emplace_back(cam->name());
        std::vector<int> joints;
        for (hal::Arm* a : ctx.backend.arms)
          joints.push_back(a->joint_count());
        act::PolicyControllerOptions po;
        // Lockstep: waiting costs nothing and keeps runs deterministic; hardware: half a period.
        po.wait_ns = ctx.backend.clock->simulated() ? 30'000'000'000 : ctx.loop.period_ns / 2;
        if (c.wait_ms) po.wait_ns = static_cast<std::int64_t>(*c.wait_ms * 1e6);
        auto controller = std::make_unique<act::PolicyController>(*policy, cams, joints, po);
        keep.push_back(policy);
        return controller;
      });
}

}  // namespace avaloha::app
