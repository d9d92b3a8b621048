// Bring-up, step 1: find every servo across baud rates and put replacements in their place.
#include "bringup_parts.hpp"

namespace avaloha::app::bringup_detail {

void Bringup::discover() {
  const auto& ids = o_.ids;
  const auto& bauds = o_.bauds;
  const auto target_baud = *p::baud_from_register(layout_.baud_register);
  namespace m = hal::maintenance;
  m::ScanOptions so;
  so.at_baud = [&](std::uint32_t baud) {
    say("  scanning IDs " + ranges(ids) + " at " + std::to_string(baud) + " bps");
  };
  so.stop = [&] { return op_.stop_requested(); };
  so.attempts = 3;  // a lost or garbled reply to a read is asked again
  std::vector<Found> found;
  auto scan_once = [&] {
    const auto scanned = m::scan(bus(), ids, bauds, so);
    if (!scanned) maintenance_failure(scanned.error(), "scanning");
    for (const auto& w : scanned->warnings)
      if (w.kind == m::ScanWarning::Kind::kBaudRefused) throw StepFailed(w.message);
    for (const auto& f : scanned->servos)
      if (std::none_of(found.begin(), found.end(),
                       [&](const Found& g) { return g.id == f.id && g.baud == f.baud; }))
        found.push_back(Found{f.id, f.baud, f.model, f.return_delay, f.torque});
  };
  // Which slots answer where they belong and which servos are elsewhere.
  std::vector<const p::ServoSlot*> missing;
  std::vector<Found> strangers;
  std::string wrong;  // a slot answering with another model: said after the listing
  auto sort_out = [&] {
    missing.clear();
    strangers.clear();
    wrong.clear();
    for (const auto& s : layout_.servos) {
      const auto it = std::find_if(found.begin(), found.end(), [&](const Found& f) {
        return f.id == s.id && f.baud == target_baud;
      });
      if (it == found.end())
        missing.push_back(&s);
      else if (it->model != s.model && wrong.empty())
        wrong = label(s.id) + " is a " + p::find_model(it->model)->name.data() +
                " where the layout has a " + std::string(p::find_model(s.model)->name) +
                ": the wrong servo is fitted (or two arms share the bus)";
    }
    for (const auto& f : found) {
      const bool placed = f.baud == target_baud && p::find_slot(layout_, f.id) != nullptr;
      if (!placed) strangers.push_back(f);
    }
  };
  scan_once();
  sort_out();
  // A ping whose reply is lost or late looks just like a missing servo: before telling the
  // operator to check a cable, look once more. Only when an empty slot has no servo of its model
  // elsewhere to fill it (a replacement at its factory place costs no rescan).
  std::map<std::uint16_t, int> unfilled;  // model -> empty slots less servos that could fill them
  for (const auto* s : missing)
    ++unfilled[s->model];
  for (const auto& f : strangers)
    --unfilled[f.model];
  if (std::any_of(unfilled.begin(), unfilled.end(), [](const auto& u) { return u.second > 0; })) {
    say("  a servo of the layout did not answer: scanning once more (a reply may have been "
        "lost)");
    scan_once();
    // In scan order again (baud as listed, then ID): the listing and the moves read alike.
    const auto order = [&](const Found& f) {
      return std::pair(std::find(bauds.begin(), bauds.end(), f.baud) - bauds.begin(), f.id);
    };
    std::sort(found.begin(), found.end(),
              [&](const Found& a, const Found& b) { return order(a) < order(b); });
    sort_out();
  }
  json listing = json::array();
  for (const auto& f : found) {
    const auto* m = p::find_model(f.model);
    listing.push_back({{"id", f.id},
                       {"baud", f.baud},
                       {"model", m ? std::string(m->name) : std::to_string(f.model)},
                       {"return_delay", f.return_delay}});
    say("  found ID " + std::to_string(f.id) + " at " + std::to_string(f.baud) +
        " bps: " + (m ? std::string(m->name) : "model " + std::to_string(f.model)));
  }
  state_["steps"]["discover"]["found"] = listing;
  if (!wrong.empty()) throw StepFailed(wrong);

  // Where each servo found elsewhere goes.
  std::map<std::string, int> assigned;  // "ID@BAUD" -> new ID
  for (const auto& a : o_.assign) {
    const auto at = a.find('@'), eq = a.find('=');
    if (at == std::string::npos || eq == std::string::npos || eq < at)
      throw ConfigError("--assign '" + a + "': use OLD_ID@BAUD=NEW_ID, e.g. 1@57600=8");
    assigned[a.substr(0, eq)] = std::stoi(a.substr(eq + 1));
  }
  struct Move {
    Found from;
    const p::ServoSlot* to;
  };
  std::vector<Move> moves;
  for (const auto& f : strangers) {
    const std::string key = std::to_string(f.id) + "@" + std::to_string(f.baud);
    const p::ServoSlot* to = nullptr;
    if (assigned.count(key)) {
      for (const auto* s : missing)
        if (s->id == assigned[key]) to = s;
      if (!to)
        throw ConfigError("--assign " + key + "=" + std::to_string(assigned[key]) +
                          ": that ID is not a missing servo of the " + std::string(layout_.name) +
                          " layout");
    } else {
      std::vector<const p::ServoSlot*> fits;
      for (const auto* s : missing)
        if (s->model == f.model) fits.push_back(s);
      if (fits.size() > 1) {
        std::string ids_list;
        for (const auto* s : fits)
          ids_list += " " + std::to_string(s->id);
        throw StepFailed("the servo at ID " + key + " could be any of IDs" + ids_list +
                         " (same model); say which with --assign " + key + "=ID");
      }
      if (fits.empty()) {
        say("  warning: ID " + key + " fits no missing servo of the layout; left alone");
        continue;
      }
      to = fits.front();
    }
    missing.erase(std::find(missing.begin(), missing.end(), to));
    moves.push_back({f, to});
  }
  if (!missing.empty()) {
    std::string list;
    for (const auto* s : missing)
      list += (list.empty() ? "" : ", ") + label(s->id) + " " +
              std::string(p::find_model(s->model)->name);
    throw StepFailed("missing: " + list +
                     " answer at no baud rate tried. Check the cable to it and its power (12 V); "
                     "a replacement servo comes at ID 1, 57600 bps. Nothing was written");
  }
  json moved = json::array();
  for (const auto& m : moves) {
    // At the servo's own baud: Return Delay Time, then ID; then the baud rate at its new ID.
    at_baud(m.from.baud);
    if (bus().ping(m.to->id).link == hal::LinkStatus::kOk)
      throw StepFailed("ID " + std::to_string(m.to->id) + " is taken at " +
                       std::to_string(m.from.baud) + " bps too; move that servo first");
    say("  ID " + std::to_string(m.from.id) + " at " + std::to_string(m.from.baud) +
        " bps goes to " + label(m.to->id) + " at " + std::to_string(target_baud) + " bps");
    const int old_baud_reg = *p::register_from_baud(m.from.baud);
    std::vector<Change> plan;
    if (m.from.torque > 0)
      plan.push_back(change(m.to->id, p::reg::kTorqueEnable, 1, 0, "EEPROM needs torque off"));
    if (m.from.return_delay != layout_.return_delay)
      plan.push_back(change(m.to->id, p::reg::kReturnDelayTime, m.from.return_delay,
                            layout_.return_delay, "each reply waits 2 us per unit"));
    plan.push_back(change(m.to->id, p::reg::kId, m.from.id, m.to->id, "its place in the layout"));
    plan.push_back(change(m.to->id, p::reg::kBaudRate, old_baud_reg, layout_.baud_register,
                          "the bus speed of the arm"));
    for (auto& x : plan) {
      x.id = m.from.id;  // written as the servo is now
      x.who = "ID " + std::to_string(m.from.id) + " at " + std::to_string(m.from.baud) + " bps";
    }
    show(plan);
    ask("Move this servo to its place?");
    // Torque and Return Delay Time at the old ID (each read back), then the ID, then the baud:
    // the servo-maintenance library's checked move.
    const auto done = hal::maintenance::move_servo(
        bus(), {m.from.id, m.from.baud}, {m.to->id, target_baud}, m.to->model, layout_.return_delay,
        [&] { return op_.stop_requested(); });
    if (!done) maintenance_failure(done.error(), "moving " + label(m.to->id) + " into place");
    state_["written"].push_back(
        {{"step", "discover"},
         {"id", m.to->id},
         {"register", "id+baud_rate"},
         {"from", std::to_string(m.from.id) + "@" + std::to_string(m.from.baud)},
         {"to", std::to_string(m.to->id) + "@" + std::to_string(target_baud)}});
    moved.push_back({{"from_id", m.from.id},
                     {"from_baud", m.from.baud},
                     {"to_id", m.to->id},
                     {"joint", std::string(m.to->joint)}});
  }
  at_baud(target_baud);
  state_["steps"]["discover"]["moved"] = moved;
  say("  all " + std::to_string(layout_.servos.size()) + " servos of the " +
      std::string(layout_.name) + " layout answer at " + std::to_string(target_baud) + " bps");
}

}  // namespace avaloha::app::bringup_detail
