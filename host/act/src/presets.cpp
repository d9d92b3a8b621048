// The ACT presets: LeRobot's configuration, a compact one LeRobot can load, and two narrow ones
// trained from scratch on a CPU that only avaloha builds.
#include <stdexcept>

#include "host/act/policy.hpp"

namespace avaloha::act {

ActConfig preset(const std::string& name) {
  ActConfig c;  // LeRobot's defaults
  if (name == "lerobot") return c;
  c.frozen_backbone_norm = false;  // trained from scratch: batch norm that learns
  // The smaller transformer of the CPU recipe. Its sizes are config.json fields, so LeRobot
  // builds the same model as long as the backbone is torchvision's ResNet-18 (width 64).
  c.dim_model = 256;
  c.n_heads = 8;
  c.dim_feedforward = 1024;
  c.n_encoder_layers = 2;
  c.n_vae_encoder_layers = 2;
  if (name == "compact") return c;
  if (name == "small") {  // the documented CPU recipe: a ResNet-18 at half width (avaloha only)
    c.backbone_width = 32;
    return c;
  }
  if (name == "tiny") {  // tests (avaloha only)
    c.dim_model = 64;
    c.n_heads = 4;
    c.dim_feedforward = 256;
    c.n_encoder_layers = 1;
    c.n_vae_encoder_layers = 1;
    c.backbone_width = 16;
    return c;
  }
  throw std::invalid_argument("'" + name +
                              "': use lerobot (the paper's model), compact (a smaller transformer "
                              "LeRobot loads), small (the CPU recipe, avaloha only) or tiny");
}

}  // namespace avaloha::act
