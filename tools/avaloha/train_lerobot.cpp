// `avaloha train --trainer lerobot`: the flags mapped onto app::LeRobotTrainRequest, the plan
// printed or run through host/app/lerobot_train, the outcome said.
#include <iostream>

#include "app/lerobot_trainer.hpp"
#include "common.hpp"
#include "train_command.hpp"

namespace avaloha::cli {

int run_lerobot_trainer(const TrainOptions& o) {
  app::LeRobotTrainRequest q;
  q.dataset = o.dataset;
  q.configuration = o.cameras;
  q.out = o.out;
  q.preset = o.preset;
  q.image = o.image;
  q.steps = o.steps;
  q.batch = o.batch;
  q.chunk = o.chunk;
  q.checkpoint_every = o.checkpoint_every;
  q.log_every = o.log_every;
  q.lr = o.lr;
  q.lr_backbone = o.lr_backbone;
  q.dropout = o.dropout;
  q.seed = o.seed;
  q.device = o.device;
  q.command = app::command_words(o.lerobot_train);
  q.extra = o.lerobot_args;
  q.codec = o.codec == "h264" ? app::VideoCodec::kH264 : app::VideoCodec::kAv1;
  const auto plan = app::plan_lerobot_train(q);
  if (o.dry_run) {
    if (o.json_out) {
      print_json(plan.to_json());
    } else {
      std::cout << "avaloha train --trainer lerobot would"
                << (plan.export_needed ? " export " + o.dataset + " -> " + plan.dataset_root +
                                             " (" + o.cameras + "), then"
                                       : std::string())
                << " run:\n ";
      for (const auto& a : plan.argv)
        std::cout << " " << a;
      std::cout << "\n";
    }
    return 0;
  }
  const auto r = app::run_lerobot_train(q, plan);
  if (r.exit_code != 0) {
    std::cerr << "avaloha train: " << plan.argv[0] << " exited with " << r.exit_code
              << " (its output is above); run the same again to resume from its last checkpoint\n";
    return 1;
  }
  if (o.json_out)
    print_json(r.log);
  else
    std::cout << "avaloha train: lerobot-train finished; checkpoint: " << r.checkpoint << "\n";
  return 0;
}

}  // namespace avaloha::cli
