// The ACT presets: LeRobot's configuration, and two smaller ones trained from scratch on a CPU.
#include <stdexcept>

#include "host/act/policy.hpp"

namespace avaloha::act {

ActConfig preset(const std::string& name) {
  ActConfig c;  // LeRobot's defaults
  if (name == "lerobot") return c;
  c.frozen_backbone_norm = false;  // trained from scratch: batch norm that learns
  if (name == "small") {
    c.dim_model = 256;
    c.n_heads = 8;
    c.dim_feedforward = 1024;
    c.n_encoder_layers = 2;
    c.n_vae_encoder_layers = 2;
    c.backbone_width = 32;
    return c;
  }
  if (name == "tiny") {
    c.dim_model = 64;
    c.n_heads = 4;
    c.dim_feedforward = 256;
    c.n_encoder_layers = 1;
    c.n_vae_encoder_layers = 1;
    c.backbone_width = 16;
    return c;
  }
  throw std::invalid_argument("'" + name + "': use lerobot (the paper's model), small or tiny");
}

}  // namespace avaloha::act
