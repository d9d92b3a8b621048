// The five AV-ALOHA simulation tasks: objects, randomised start ranges and staged success rules.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

namespace avaloha::sim {

// Answers "is any geom of group a in contact with any geom of group b"; groups are task-specific
// indices into TaskInfo::groups. The world answers from MuJoCo's contact list; tests answer from
// hand-written sets, so the rules can be checked on their own.
class ContactQuery {
 public:
  virtual ~ContactQuery() = default;
  virtual bool touching(int a, int b) const = 0;
};

// Task state carried across steps (thread needle latches "threaded").
struct StageLatch {
  bool threaded = false;
};

using StageFn = int (*)(const ContactQuery& contacts, StageLatch& latch);

// A set of geoms named by exact name or by prefix ("left" = every left-arm finger geom).
struct GeomGroup {
  std::string_view name;
  std::string_view pattern;
  bool prefix;
};

// Uniform start range of one object's body position; `same_as` >= 0 copies that object's draw.
struct ObjectStart {
  std::string_view body;
  std::string_view joint;
  double x0, x1, y0, y1, z0, z1;
  int same_as = -1;
};

struct TaskInfo {
  std::string_view name;        // "peg_insertion"
  std::string_view model_file;  // "task_peg_insertion.xml"
  std::string_view description;
  int episode_length;  // control steps of 0.04 s
  int max_stage;
  std::span<const std::string_view> stage_names;  // stage_names[k-1] names stage k
  std::span<const GeomGroup> groups;
  std::span<const ObjectStart> objects;
  StageFn stage;
};

std::span<const TaskInfo> all_tasks() noexcept;
const TaskInfo* find_task(std::string_view name) noexcept;
// "peg_insertion, slot_insertion, ..." for error messages.
std::string_view task_names() noexcept;

// The columns of the paper's success table: per task, the stage that counts as "grasp" and the
// final stage (the second column: insert, insert, hook, pour, thread).
struct SuccessColumns {
  int grasp_stage;
  std::string_view final_name;
};
SuccessColumns success_columns(const TaskInfo& task) noexcept;

}  // namespace avaloha::sim
