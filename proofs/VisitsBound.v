(** * Theorem 5: expected visits bound the failure probability (what [safe_imitation_lp] relies on).

    A Markov chain on transient states [0 .. n-1] with substochastic matrix [Q] (mass that leaves goes
    to absorbing terminal states) and a set [F] of transient states ("forbidden", a boolean predicate).
    - [hit T s]: probability, starting in [s], of being in [F] at some time [t < T];
    - [visits T s]: expected number of times [t < T] spent in [F], starting in [s].
    Both are defined by the usual one-step recursions (first-step analysis).  The hitting probability
    of [F] is the increasing limit of [hit T] as [T -> infinity], so a bound for every [T] bounds it.

    Main results:
    - [hit_le_visits]: P(hit F within T steps) <= E[visits to F within T steps];
    - [failure_probability_bound]: for any nonnegative [x] with [x >= d0 + Q^T x] (in particular the
      occupancy, a solution of the flow equations), [sum_s d0 s * hit T s <= sum_{s in F} x s];
    - [safe_lp_failure_bound]: the state-action form used by the LP: if [mu >= 0] satisfies the flow
      constraints and [sum_{s in F} sum_a mu(s, a) <= delta], the policy extracted from [mu] reaches [F]
      with probability at most [delta] (no properness assumption needed).
    - [markov_count]: the trajectory form, P(N >= 1) <= E[N] for a nonnegative count [N].

    Written proof: proofs/visits_bound_failure.md.  Numerical tests:
    tests/safety/test_guarantees.py::test_visits_bound_failure_probability and
    tests/safety/test_guarantees.py::test_safe_imitation_lp_failure_bound. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums OccupancyNonneg.
Open Scope R_scope.

Definition ind (F : nat -> bool) (s : nat) : R := if F s then 1 else 0.

(** [sum_{s in F} y s]. *)
Definition mass_on (n : nat) (F : nat -> bool) (y : nat -> R) : R := sum n (fun s => ind F s * y s).

Fixpoint hit (n : nat) (Q : nat -> nat -> R) (F : nat -> bool) (T : nat) (s : nat) : R :=
  match T with
  | O => 0
  | S T' => if F s then 1 else sum n (fun j => Q s j * hit n Q F T' j)
  end.

Fixpoint visits (n : nat) (Q : nat -> nat -> R) (F : nat -> bool) (T : nat) (s : nat) : R :=
  match T with
  | O => 0
  | S T' => ind F s + sum n (fun j => Q s j * visits n Q F T' j)
  end.

Lemma ind_nonneg : forall F s, 0 <= ind F s.
Proof. intros F s. unfold ind. destruct (F s); lra. Qed.

Lemma hit_nonneg : forall n Q F, nonneg_matrix n Q ->
  forall T s, (s < n)%nat -> 0 <= hit n Q F T s.
Proof.
  intros n Q F HQ T. induction T as [|T IH]; intros s Hs; simpl; [lra|].
  destruct (F s); [lra|]. apply sum_nonneg. intros j Hj.
  apply Rmult_le_pos; [apply HQ; assumption | apply IH; exact Hj].
Qed.

Lemma visits_nonneg : forall n Q F, nonneg_matrix n Q ->
  forall T s, (s < n)%nat -> 0 <= visits n Q F T s.
Proof.
  intros n Q F HQ T. induction T as [|T IH]; intros s Hs; simpl; [lra|].
  assert (0 <= sum n (fun j => Q s j * visits n Q F T j)).
  { apply sum_nonneg. intros j Hj. apply Rmult_le_pos; [apply HQ; assumption | apply IH; exact Hj]. }
  pose proof (ind_nonneg F s). lra.
Qed.

(** P(hit F within T steps) <= E[number of visits to F within T steps]. *)
Theorem hit_le_visits : forall n Q F, nonneg_matrix n Q ->
  forall T s, (s < n)%nat -> hit n Q F T s <= visits n Q F T s.
Proof.
  intros n Q F HQ T. induction T as [|T IH]; intros s Hs; simpl; [lra|].
  unfold ind. destruct (F s).
  - assert (0 <= sum n (fun j => Q s j * visits n Q F T j)).
    { apply sum_nonneg. intros j Hj.
      apply Rmult_le_pos; [apply HQ; assumption | apply visits_nonneg; assumption]. }
    lra.
  - rewrite Rplus_0_l. apply sum_le. intros j Hj. apply Rmult_le_compat_l; [apply HQ; assumption|].
    apply IH. exact Hj.
Qed.

(** Expected visits from any nonnegative initial vector [z] are bounded by the mass on [F] of any
    nonnegative supersolution [y >= z + Q^T y] of the flow equations. *)
Theorem expected_visits_le_supersolution : forall n Q F, nonneg_matrix n Q ->
  forall T (z y : nat -> R), nonneg_vector n z -> nonneg_vector n y ->
  (forall j, (j < n)%nat -> z j + flowT n Q y j <= y j) ->
  dot n z (visits n Q F T) <= mass_on n F y.
Proof.
  intros n Q F HQ T. induction T as [|T IH]; intros z y Hz Hy Hsup.
  - unfold dot, mass_on. simpl. apply sum_le. intros i Hi. rewrite Rmult_0_r.
    apply Rmult_le_pos; [apply ind_nonneg | apply Hy; exact Hi].
  - assert (Hsplit : dot n z (visits n Q F (S T))
                     = sum n (fun s => z s * ind F s) + dot n (flowT n Q z) (visits n Q F T)).
    { unfold dot. simpl. rewrite <- sum_plus.
      transitivity (sum n (fun s => z s * ind F s + sum n (fun j => z s * (Q s j * visits n Q F T j)))).
      - apply sum_ext. intros s _. rewrite sum_scal_l. ring.
      - rewrite sum_plus, sum_plus. f_equal. rewrite sum_swap. apply sum_ext. intros j _.
        unfold flowT. rewrite <- sum_scal_r. apply sum_ext. intros. ring. }
    rewrite Hsplit.
    set (y' := fun j => y j - z j).
    assert (Hy' : nonneg_vector n y').
    { intros j Hj. unfold y'. pose proof (Hsup j Hj). pose proof (flowT_nonneg n Q y HQ Hy j Hj). lra. }
    assert (Hsup' : forall j, (j < n)%nat -> flowT n Q z j + flowT n Q y' j <= y' j).
    { intros j Hj. unfold y'. unfold flowT at 2.
      replace (sum n (fun i => Q i j * (y i - z i))) with (flowT n Q y j - flowT n Q z j).
      - pose proof (Hsup j Hj). lra.
      - unfold flowT. rewrite <- sum_minus. apply sum_ext. intros. ring. }
    pose proof (IH (flowT n Q z) y' (flowT_nonneg n Q z HQ Hz) Hy' Hsup') as H.
    unfold mass_on in *. unfold y' in H.
    replace (sum n (fun s => ind F s * y s))
      with (sum n (fun s => z s * ind F s) + sum n (fun s => ind F s * (y s - z s))).
    + lra.
    + rewrite <- sum_plus. apply sum_ext. intros. ring.
Qed.

(** The failure bound: the probability of reaching [F] within any horizon [T], from [d0], is at most
    the occupancy's mass on [F]. *)
Theorem failure_probability_bound : forall n (Q : nat -> nat -> R) (F : nat -> bool) (d0 x : nat -> R),
  nonneg_matrix n Q -> nonneg_vector n d0 -> nonneg_vector n x ->
  (forall j, (j < n)%nat -> d0 j + flowT n Q x j <= x j) ->
  forall T, dot n d0 (hit n Q F T) <= mass_on n F x.
Proof.
  intros n Q F d0 x HQ Hd0 Hx Hsup T.
  eapply Rle_trans; [|apply (expected_visits_le_supersolution n Q F HQ T d0 x); assumption].
  unfold dot. apply sum_le. intros s Hs. apply Rmult_le_compat_l; [apply Hd0; exact Hs|].
  apply hit_le_visits; assumption.
Qed.

(** With the hypotheses of Theorem 4 the nonnegativity of [x] need not be assumed. *)
Corollary failure_probability_bound_flow : forall n Q F (d0 x : nat -> R),
  nonneg_matrix n Q -> substochastic n Q -> I_minus_QT_injective n Q ->
  nonneg_vector n d0 -> solves_flow n Q d0 x ->
  forall T, dot n d0 (hit n Q F T) <= mass_on n F x.
Proof.
  intros n Q F d0 x HQ HS Hinj Hd0 Hx T. apply failure_probability_bound; try assumption.
  - apply (occupancy_nonnegative n Q d0 x); assumption.
  - intros j Hj. right. symmetry. apply Hx. exact Hj.
Qed.

(** ** Entries instead of visits

    An entry into [F] is a time [t] with [s_t] in [F] and [t = 0] or [s_(t-1)] not in [F].  Their
    expected number, [E[entries] = sum_{s in F} (d0 s + sum_{s' not in F} Q s' s * x s')], lies between
    the failure probability and the expected number of visits. *)
Definition entries_mass (n : nat) (Q : nat -> nat -> R) (F : nat -> bool) (d0 x : nat -> R) : R :=
  sum n (fun s => ind F s * (d0 s + flowT n Q (fun s' => (1 - ind F s') * x s') s)).

(** [F] made absorbing: its rows are cut, which does not change the probability of reaching it. *)
Definition absorb (F : nat -> bool) (Q : nat -> nat -> R) : nat -> nat -> R :=
  fun s j => if F s then 0 else Q s j.

Lemma hit_absorb : forall n Q F T s, hit n (absorb F Q) F T s = hit n Q F T s.
Proof.
  intros n Q F T. induction T as [|T IH]; intros s; simpl; [reflexivity|].
  destruct (F s) eqn:EF; [reflexivity|]. apply sum_ext. intros j _. unfold absorb. rewrite EF, IH.
  reflexivity.
Qed.

Lemma ind_cases : forall F s, (F s = true /\ ind F s = 1) \/ (F s = false /\ ind F s = 0).
Proof. intros F s. unfold ind. destruct (F s); [left|right]; split; reflexivity. Qed.

Theorem entries_le_visits : forall n Q F (d0 x : nat -> R),
  nonneg_matrix n Q -> nonneg_vector n x ->
  (forall j, (j < n)%nat -> d0 j + flowT n Q x j <= x j) ->
  entries_mass n Q F d0 x <= mass_on n F x.
Proof.
  intros n Q F d0 x HQ Hx Hsup. unfold entries_mass, mass_on. apply sum_le. intros s Hs.
  apply Rmult_le_compat_l; [apply ind_nonneg|].
  eapply Rle_trans; [|apply Hsup; exact Hs]. apply Rplus_le_compat_l. unfold flowT. apply sum_le.
  intros i Hi. apply Rmult_le_compat_l; [apply HQ; assumption|].
  pose proof (Hx i Hi). destruct (ind_cases F i) as [[_ E]|[_ E]]; rewrite E; lra.
Qed.

(** P(reach F within T steps) <= E[entries into F]. *)
Theorem failure_probability_le_entries : forall n Q F (d0 x : nat -> R),
  nonneg_matrix n Q -> nonneg_vector n d0 -> nonneg_vector n x ->
  (forall j, (j < n)%nat -> d0 j + flowT n Q x j <= x j) ->
  forall T, dot n d0 (hit n Q F T) <= entries_mass n Q F d0 x.
Proof.
  intros n Q F d0 x HQ Hd0 Hx Hsup T.
  (* x' = x off F, the entry flow on F, is a supersolution for the chain with F absorbing *)
  set (x' := fun s => if F s then d0 s + flowT n Q (fun s' => (1 - ind F s') * x s') s else x s).
  assert (HQa : nonneg_matrix n (absorb F Q)).
  { intros i j Hi Hj. unfold absorb. destruct (F i); [lra | apply HQ; assumption]. }
  assert (Hflow_eq : forall j, flowT n (absorb F Q) x' j = flowT n Q (fun s' => (1 - ind F s') * x s') j).
  { intros j. unfold flowT. apply sum_ext. intros i _. unfold absorb, x', ind.
    destruct (F i); ring. }
  assert (Hx'nn : nonneg_vector n x').
  { intros s Hs. unfold x'. destruct (F s); [|apply Hx; exact Hs].
    assert (0 <= flowT n Q (fun s' => (1 - ind F s') * x s') s).
    { apply flowT_nonneg; [exact HQ| |exact Hs]. intros i Hi. pose proof (Hx i Hi).
      destruct (ind_cases F i) as [[_ E]|[_ E]]; rewrite E; lra. }
    pose proof (Hd0 s Hs). lra. }
  assert (Hsup' : forall j, (j < n)%nat -> d0 j + flowT n (absorb F Q) x' j <= x' j).
  { intros j Hj. rewrite Hflow_eq. unfold x'. destruct (F j) eqn:EF; [lra|].
    eapply Rle_trans; [|apply Hsup; exact Hj]. apply Rplus_le_compat_l. unfold flowT. apply sum_le.
    intros i Hi. apply Rmult_le_compat_l; [apply HQ; assumption|].
    pose proof (Hx i Hi). destruct (ind_cases F i) as [[_ E]|[_ E]]; rewrite E; lra. }
  pose proof (failure_probability_bound n (absorb F Q) F d0 x' HQa Hd0 Hx'nn Hsup' T) as H.
  assert (Hh : dot n d0 (hit n (absorb F Q) F T) = dot n d0 (hit n Q F T)).
  { unfold dot. apply sum_ext. intros. rewrite hit_absorb. reflexivity. }
  rewrite <- Hh. eapply Rle_trans; [exact H|]. right. unfold mass_on, entries_mass. apply sum_ext.
  intros s _. unfold x', ind. destruct (F s); ring.
Qed.

(** ** The state-action form, as the LP uses it *)

(** [P s a s'] = P(s' | s, a) restricted to transient [s'], [mu s a] an LP point, [pi] the policy
    extracted from it: [pi s a = mu s a / x s] where [x s = sum_a mu s a > 0], and any distribution
    (here: any nonnegative numbers) where [x s = 0]. *)
Definition state_mass (A : nat) (mu : nat -> nat -> R) : nat -> R := fun s => sum A (mu s).

Definition policy_matrix (A : nat) (P : nat -> nat -> nat -> R) (pi : nat -> nat -> R) :
  nat -> nat -> R := fun s s' => sum A (fun a => pi s a * P s a s').

(** The extracted policy reproduces the LP's flow: for any weights [g],
    [sum_s' Q_pi(s', j) g(s') x(s') = sum_s' g(s') sum_a P(j | s', a) mu(s', a)]. *)
Lemma policy_flow_matches_lp_weighted : forall n A (P : nat -> nat -> nat -> R) (mu pi : nat -> nat -> R)
  (g : nat -> R),
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  forall j, flowT n (policy_matrix A P pi) (fun s => g s * state_mass A mu s) j
            = sum n (fun s => g s * sum A (fun a => P s a j * mu s a)).
Proof.
  intros n A P mu pi g Hmu Hpi j. unfold flowT. apply sum_ext. intros s Hs.
  unfold policy_matrix. rewrite <- sum_scal_r, <- sum_scal_l.
  assert (Hx : 0 <= state_mass A mu s) by (apply sum_nonneg; intros a Ha; apply Hmu; assumption).
  destruct (Rle_lt_or_eq_dec 0 (state_mass A mu s) Hx) as [Hpos|Hzero].
  - apply sum_ext. intros a Ha. rewrite (Hpi s a Hs Ha Hpos). field. lra.
  - assert (Hz : forall a, (a < A)%nat -> mu s a = 0).
    { apply sum_nonneg_eq_0; [intros a Ha; apply Hmu; assumption | symmetry; exact Hzero]. }
    apply sum_ext. intros a Ha. rewrite (Hz a Ha), <- Hzero. ring.
Qed.

Lemma policy_flow_matches_lp : forall n A (P : nat -> nat -> nat -> R) (mu pi : nat -> nat -> R),
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  forall j, flowT n (policy_matrix A P pi) (state_mass A mu) j
            = sum n (fun s => sum A (fun a => P s a j * mu s a)).
Proof.
  intros n A P mu pi Hmu Hpi j.
  transitivity (flowT n (policy_matrix A P pi) (fun s => 1 * state_mass A mu s) j).
  - unfold flowT. apply sum_ext. intros. ring.
  - rewrite (policy_flow_matches_lp_weighted n A P mu pi (fun _ => 1) Hmu Hpi j).
    apply sum_ext. intros. ring.
Qed.

(** The bound [safe_imitation_lp] relies on: an LP point [mu >= 0] satisfying the flow constraints
    (thesis eq. 4.10) with [sum_{s in F} sum_a mu(s, a) <= delta] yields a policy whose probability of
    reaching [F] (within any horizon, hence ever) from [d0] is at most [delta]. *)
Theorem safe_lp_failure_bound : forall n A (P : nat -> nat -> nat -> R) (mu pi : nat -> nat -> R)
  (d0 : nat -> R) (F : nat -> bool) (delta : R),
  (forall s a s', (s < n)%nat -> (a < A)%nat -> (s' < n)%nat -> 0 <= P s a s') ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= pi s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  nonneg_vector n d0 ->
  (forall s, (s < n)%nat -> state_mass A mu s = d0 s + sum n (fun s' => sum A (fun a => P s' a s * mu s' a))) ->
  mass_on n F (state_mass A mu) <= delta ->
  forall T, dot n d0 (hit n (policy_matrix A P pi) F T) <= delta.
Proof.
  intros n A P mu pi d0 F delta HP Hmu Hpi Hext Hd0 Hflow Hdelta T.
  eapply Rle_trans; [|exact Hdelta]. apply failure_probability_bound.
  - intros i j Hi Hj. apply sum_nonneg. intros a Ha.
    apply Rmult_le_pos; [apply Hpi | apply HP]; assumption.
  - exact Hd0.
  - intros s Hs. apply sum_nonneg. intros a Ha. apply Hmu; assumption.
  - intros j Hj. rewrite (policy_flow_matches_lp n A P mu pi Hmu Hext j). right. symmetry.
    apply Hflow. exact Hj.
Qed.

(** The same with the constraint on expected entries, the quantity [safe_imitation_lp] bounds:
    [sum_{s in F} (d0 s + sum_{s' not in F} sum_a P(s | s', a) mu(s', a)) <= delta]. *)
Theorem safe_lp_failure_bound_entries : forall n A (P : nat -> nat -> nat -> R) (mu pi : nat -> nat -> R)
  (d0 : nat -> R) (F : nat -> bool) (delta : R),
  (forall s a s', (s < n)%nat -> (a < A)%nat -> (s' < n)%nat -> 0 <= P s a s') ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= pi s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  nonneg_vector n d0 ->
  (forall s, (s < n)%nat -> state_mass A mu s = d0 s + sum n (fun s' => sum A (fun a => P s' a s * mu s' a))) ->
  sum n (fun s => ind F s * (d0 s + sum n (fun s' => (1 - ind F s') * sum A (fun a => P s' a s * mu s' a))))
    <= delta ->
  forall T, dot n d0 (hit n (policy_matrix A P pi) F T) <= delta.
Proof.
  intros n A P mu pi d0 F delta HP Hmu Hpi Hext Hd0 Hflow Hdelta T.
  eapply Rle_trans; [|exact Hdelta].
  eapply Rle_trans; [apply (failure_probability_le_entries n _ F d0 (state_mass A mu))|].
  - intros i j Hi Hj. apply sum_nonneg. intros a Ha.
    apply Rmult_le_pos; [apply Hpi | apply HP]; assumption.
  - exact Hd0.
  - intros s Hs. apply sum_nonneg. intros a Ha. apply Hmu; assumption.
  - intros j Hj. rewrite (policy_flow_matches_lp n A P mu pi Hmu Hext j). right. symmetry.
    apply Hflow. exact Hj.
  - right. unfold entries_mass. apply sum_ext. intros s _. f_equal. f_equal.
    apply (policy_flow_matches_lp_weighted n A P mu pi (fun s' => 1 - ind F s') Hmu Hext s).
Qed.

(** ** Over all horizons at once

    The failure probability [P(reach F)] is the supremum over [T] of the finite-horizon probabilities
    (an increasing limit).  Whatever that supremum is, the bound passes to it. *)
Theorem failure_probability_sup_bound : forall n (Q : nat -> nat -> R) (F : nat -> bool) (d0 x : nat -> R)
  (p_fail : R),
  nonneg_matrix n Q -> nonneg_vector n d0 -> nonneg_vector n x ->
  (forall j, (j < n)%nat -> d0 j + flowT n Q x j <= x j) ->
  is_lub (fun y => exists T, y = dot n d0 (hit n Q F T)) p_fail ->
  p_fail <= entries_mass n Q F d0 x /\ entries_mass n Q F d0 x <= mass_on n F x.
Proof.
  intros n Q F d0 x p_fail HQ Hd0 Hx Hsup [_ Hleast]. split.
  - apply Hleast. intros y [T ->]. apply failure_probability_le_entries; assumption.
  - apply entries_le_visits; assumption.
Qed.

(** The supremum exists: the finite-horizon probabilities are bounded (by the occupancy's mass). *)
Lemma failure_probability_sup_exists : forall n (Q : nat -> nat -> R) (F : nat -> bool) (d0 x : nat -> R),
  nonneg_matrix n Q -> nonneg_vector n d0 -> nonneg_vector n x ->
  (forall j, (j < n)%nat -> d0 j + flowT n Q x j <= x j) ->
  exists p_fail, is_lub (fun y => exists T, y = dot n d0 (hit n Q F T)) p_fail.
Proof.
  intros n Q F d0 x HQ Hd0 Hx Hsup.
  destruct (completeness (fun y => exists T, y = dot n d0 (hit n Q F T))) as [l Hl].
  - exists (mass_on n F x). intros y [T ->]. apply failure_probability_bound; assumption.
  - exists (dot n d0 (hit n Q F 0)). exists 0%nat. reflexivity.
  - exists l. exact Hl.
Qed.

(** ** The trajectory form: Markov's inequality for a count *)

(** Over [m] trajectories with probabilities [p k] (a finite-support law, e.g. the trajectories of
    length at most [T]), and the number [N k >= 0] of visits to [F] along trajectory [k]:
    [P(N >= 1) <= E[N]].  Trajectory [k] visits [F] iff [N k >= 1]. *)
Theorem markov_count : forall m (p N : nat -> R),
  nonneg_vector m p -> nonneg_vector m N ->
  sum m (fun k => p k * (if Rle_dec 1 (N k) then 1 else 0)) <= sum m (fun k => p k * N k).
Proof.
  intros m p N Hp HN. apply sum_le. intros k Hk. apply Rmult_le_compat_l; [apply Hp; exact Hk|].
  destruct (Rle_dec 1 (N k)); [assumption | apply HN; exact Hk].
Qed.

(** [E[N] = sum_{s in F} sum_a mu(s, a)] when [mu s a = E[number of visits to (s, a)]]
    ([c k s a] = number of visits of trajectory [k] to [(s, a)]): linearity of expectation. *)
Theorem expected_count_is_occupancy_mass : forall m n A (p : nat -> R) (c : nat -> nat -> nat -> R)
  (F : nat -> bool),
  sum m (fun k => p k * sum n (fun s => ind F s * sum A (fun a => c k s a)))
  = mass_on n F (state_mass A (fun s a => sum m (fun k => p k * c k s a))).
Proof.
  intros m n A p c F. unfold mass_on, state_mass.
  transitivity (sum m (fun k => sum n (fun s => ind F s * sum A (fun a => p k * c k s a)))).
  - apply sum_ext. intros k _. rewrite <- sum_scal_l. apply sum_ext. intros s _.
    rewrite (sum_scal_l A (p k) (fun a => c k s a)). ring.
  - rewrite sum_swap. apply sum_ext. intros s _.
    rewrite (sum_swap A m (fun a k => p k * c k s a)). rewrite <- sum_scal_l. reflexivity.
Qed.
