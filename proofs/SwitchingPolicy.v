(** * Theorem 6: when the switching policy (thesis eq. 4.12) is no less safe than pure imitation.

    Notation as in VisitsBound.v: [hit n Q F T s] is the probability of reaching [F] within [T] steps
    from [s] under the state-transition matrix [Q].  [Q_IL] is the imitation policy's matrix, [Q_safe]
    the safe policy's, and the switching policy uses [Q_safe] on the states of [U] (the unsafe set)
    and [Q_IL] elsewhere.  [p_IL] is the imitation policy's probability of reaching [F]: it is 1 on [F]
    and satisfies [p_IL s = sum_j Q_IL s j * p_IL j] off [F] (first-step analysis).

    The switching policy is NOT safer in general (counterexample in proofs/switching_policy.md).
    Proved here:
    - [hit_le_supersolution]: any nonnegative [p] with [p >= 1] on [F] and [p >= Q p] off [F] bounds
      the reach probability of every horizon (the comparison principle);
    - [switching_improvement]: the one-step improvement condition on [U],
      [sum_j Q_safe s j * p_IL j <= p_IL s], implies [P_switch(reach F) <= p_IL] from every state;
    - [switching_closed_pmin]: if [p_safe <= p_IL] everywhere (e.g. [pi_safe] minimises the reach
      probability) and [U] is closed under [pi_safe] (its transient successors stay in [U] or [F]),
      switching is no less safe either.

    Written proof: proofs/switching_policy.md.  Numerical test:
    tests/safety/test_guarantees.py::test_switching_policy_improvement_condition. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums OccupancyNonneg VisitsBound.
Open Scope R_scope.

Definition row (n : nat) (Q : nat -> nat -> R) (p : nat -> R) (s : nat) : R := sum n (fun j => Q s j * p j).

Definition switch (U : nat -> bool) (Q_safe Q_IL : nat -> nat -> R) : nat -> nat -> R :=
  fun s j => if U s then Q_safe s j else Q_IL s j.

(** Comparison principle: a nonnegative supersolution bounds the reach probability. *)
Theorem hit_le_supersolution : forall n (Q : nat -> nat -> R) (F : nat -> bool) (p : nat -> R),
  nonneg_matrix n Q -> nonneg_vector n p ->
  (forall s, (s < n)%nat -> F s = true -> 1 <= p s) ->
  (forall s, (s < n)%nat -> F s = false -> row n Q p s <= p s) ->
  forall T s, (s < n)%nat -> hit n Q F T s <= p s.
Proof.
  intros n Q F p HQ Hp HF Hsup T. induction T as [|T IH]; intros s Hs; simpl.
  - apply Hp. exact Hs.
  - destruct (F s) eqn:EF.
    + apply HF; assumption.
    + eapply Rle_trans; [|apply Hsup; assumption]. unfold row. apply sum_le. intros j Hj.
      apply Rmult_le_compat_l; [apply HQ; assumption | apply IH; exact Hj].
Qed.

Lemma switch_nonneg : forall n U Q_safe Q_IL, nonneg_matrix n Q_safe -> nonneg_matrix n Q_IL ->
  nonneg_matrix n (switch U Q_safe Q_IL).
Proof.
  intros n U Qs Qi Hs Hi i j Hi' Hj'. unfold switch. destruct (U i); [apply Hs | apply Hi]; assumption.
Qed.

(** Policy improvement for the reach probability: the one-step condition on [U] suffices. *)
Theorem switching_improvement : forall n (Q_safe Q_IL : nat -> nat -> R) (U F : nat -> bool)
  (p_IL : nat -> R),
  nonneg_matrix n Q_safe -> nonneg_matrix n Q_IL -> nonneg_vector n p_IL ->
  (forall s, (s < n)%nat -> F s = true -> p_IL s = 1) ->
  (forall s, (s < n)%nat -> F s = false -> p_IL s = row n Q_IL p_IL s) ->
  (forall s, (s < n)%nat -> U s = true -> F s = false -> row n Q_safe p_IL s <= p_IL s) ->
  forall T s, (s < n)%nat -> hit n (switch U Q_safe Q_IL) F T s <= p_IL s.
Proof.
  intros n Qs Qi U F p HQs HQi Hp HF Hfix Himp T s Hs.
  apply hit_le_supersolution; try assumption.
  - apply switch_nonneg; assumption.
  - intros t Ht EF. rewrite (HF t Ht EF). lra.
  - intros t Ht EF. unfold row, switch. destruct (U t) eqn:EU.
    + apply Himp; assumption.
    + rewrite (Hfix t Ht EF). right. reflexivity.
Qed.

(** Over all horizons: the switching policy's failure probability (the supremum over [T]) is at most
    the imitation policy's. *)
Corollary switching_improvement_sup : forall n (Q_safe Q_IL : nat -> nat -> R) (U F : nat -> bool)
  (p_IL : nat -> R) (s : nat) (p_switch : R),
  nonneg_matrix n Q_safe -> nonneg_matrix n Q_IL -> nonneg_vector n p_IL ->
  (forall s, (s < n)%nat -> F s = true -> p_IL s = 1) ->
  (forall s, (s < n)%nat -> F s = false -> p_IL s = row n Q_IL p_IL s) ->
  (forall s, (s < n)%nat -> U s = true -> F s = false -> row n Q_safe p_IL s <= p_IL s) ->
  (s < n)%nat ->
  is_lub (fun y => exists T, y = hit n (switch U Q_safe Q_IL) F T s) p_switch ->
  p_switch <= p_IL s.
Proof.
  intros n Qs Qi U F p s psw HQs HQi Hp HF Hfix Himp Hs [_ Hleast].
  apply Hleast. intros y [T ->]. apply switching_improvement; assumption.
Qed.

(** Switching on a set closed under [pi_safe], where [pi_safe]'s reach probability is nowhere larger
    than the imitation policy's (true when [pi_safe] is the minimal-reach-probability policy). *)
Theorem switching_closed_pmin : forall n (Q_safe Q_IL : nat -> nat -> R) (U F : nat -> bool)
  (p_safe p_IL : nat -> R),
  nonneg_matrix n Q_safe -> nonneg_matrix n Q_IL -> nonneg_vector n p_safe ->
  (forall s, (s < n)%nat -> F s = true -> p_safe s = 1 /\ p_IL s = 1) ->
  (forall s, (s < n)%nat -> F s = false -> p_IL s = row n Q_IL p_IL s) ->
  (forall s, (s < n)%nat -> F s = false -> p_safe s = row n Q_safe p_safe s) ->
  (forall s, (s < n)%nat -> p_safe s <= p_IL s) ->
  (forall s j, (s < n)%nat -> (j < n)%nat -> U s = true -> F s = false -> 0 < Q_safe s j ->
     U j = true \/ F j = true) ->
  forall T s, (s < n)%nat -> hit n (switch U Q_safe Q_IL) F T s <= p_IL s.
Proof.
  intros n Qs Qi U F ps pi HQs HQi Hps HF Hfi Hfs Hle Hclosed T s Hs.
  set (p := fun t => if U t then ps t else pi t).
  assert (Hp_le : forall t, (t < n)%nat -> p t <= pi t).
  { intros t Ht. unfold p. destruct (U t); [apply Hle; exact Ht | lra]. }
  assert (Hp_nn : nonneg_vector n p).
  { intros t Ht. unfold p. destruct (U t); [apply Hps; exact Ht|].
    pose proof (Hps t Ht). pose proof (Hle t Ht). lra. }
  eapply Rle_trans; [|apply Hp_le; exact Hs].
  apply hit_le_supersolution; try assumption.
  - apply switch_nonneg; assumption.
  - intros t Ht EF. unfold p. destruct (HF t Ht EF) as [E1 E2]. destruct (U t); lra.
  - intros t Ht EF. unfold row, switch. destruct (U t) eqn:EU.
    + unfold p at 2. rewrite EU. rewrite (Hfs t Ht EF). right. unfold row. apply sum_ext. intros j Hj.
      destruct (Rle_lt_or_eq_dec 0 (Qs t j) (HQs t j Ht Hj)) as [Hpos|Hz].
      * destruct (Hclosed t j Ht Hj EU EF Hpos) as [HU|HFj]; unfold p.
        -- rewrite HU. reflexivity.
        -- destruct (U j); [reflexivity|]. destruct (HF j Hj HFj) as [E1 E2]. rewrite E1, E2. reflexivity.
      * rewrite <- Hz. ring.
    + unfold p at 2. rewrite EU. rewrite (Hfi t Ht EF). unfold row. apply sum_le. intros j Hj.
      apply Rmult_le_compat_l; [apply HQi; assumption | apply Hp_le; exact Hj].
Qed.

(** ** The counterexample of proofs/switching_policy.md, machine-checked

    Transient states 0 = s0, 1 = s1, 2 = f (forbidden); the terminal state g is left out (rows sum to
    less than 1).  [pi_IL] plays d in s0 (f w.p. 1/2, g w.p. 1/2) and h in s1 (f w.p. 1); [pi_safe]
    plays c in s0 (f w.p. 1/10, s1 w.p. 9/10) and e in s1 (g w.p. 1); f goes to g.  Switching on
    U = {s0} fails w.p. 1 within 3 steps, while pure imitation never exceeds 1/2 and [pi_safe] alone
    never exceeds 1/10; the one-step improvement condition fails at s0. *)

Definition cex_Q_IL (s j : nat) : R :=
  match s, j with
  | 0%nat, 2%nat => 1 / 2
  | 1%nat, 2%nat => 1
  | _, _ => 0
  end.

Definition cex_Q_safe (s j : nat) : R :=
  match s, j with
  | 0%nat, 1%nat => 9 / 10
  | 0%nat, 2%nat => 1 / 10
  | _, _ => 0
  end.

Definition cex_F (s : nat) : bool := Nat.eqb s 2.
Definition cex_U (s : nat) : bool := Nat.eqb s 0.
Definition cex_p_IL (s : nat) : R := match s with 0%nat => 1 / 2 | _ => 1 end.
Definition cex_p_safe (s : nat) : R := match s with 0%nat => 1 / 10 | 1%nat => 0 | _ => 1 end.

Lemma cex_nonneg_IL : nonneg_matrix 3 cex_Q_IL.
Proof.
  intros i j Hi Hj. destruct i as [|[|[|i]]]; destruct j as [|[|[|j]]]; unfold cex_Q_IL; try lra; lia.
Qed.

Lemma cex_nonneg_safe : nonneg_matrix 3 cex_Q_safe.
Proof.
  intros i j Hi Hj. destruct i as [|[|[|i]]]; destruct j as [|[|[|j]]]; unfold cex_Q_safe; try lra; lia.
Qed.

Theorem switching_counterexample :
  (forall T, hit 3 cex_Q_IL cex_F T 0 <= 1 / 2) /\
  (forall T, hit 3 cex_Q_safe cex_F T 0 <= 1 / 10) /\
  hit 3 (switch cex_U cex_Q_safe cex_Q_IL) cex_F 3 0 = 1 /\
  row 3 cex_Q_safe cex_p_IL 0 > cex_p_IL 0.
Proof.
  split; [|split; [|split]].
  - intros T. apply (hit_le_supersolution 3 cex_Q_IL cex_F cex_p_IL cex_nonneg_IL); [| | |lia].
    + intros s Hs. destruct s as [|s]; cbv [cex_p_IL]; lra.
    + intros s Hs EF. destruct s as [|[|[|s]]]; cbv [cex_p_IL]; [discriminate EF | discriminate EF | lra | lia].
    + intros s Hs EF. destruct s as [|[|[|s]]]; [| | discriminate | lia];
        cbv [row sum cex_Q_IL cex_p_IL]; lra.
  - intros T. apply (hit_le_supersolution 3 cex_Q_safe cex_F cex_p_safe cex_nonneg_safe); [| | |lia].
    + intros s Hs. destruct s as [|[|s]]; cbv [cex_p_safe]; lra.
    + intros s Hs EF. destruct s as [|[|[|s]]]; cbv [cex_p_safe]; [discriminate EF | discriminate EF | lra | lia].
    + intros s Hs EF. destruct s as [|[|[|s]]]; [| | discriminate | lia];
        cbv [row sum cex_Q_safe cex_p_safe]; lra.
  - cbv [hit sum switch cex_U cex_F cex_Q_safe cex_Q_IL Nat.eqb]. lra.
  - cbv [row sum cex_Q_safe cex_p_IL]. lra.
Qed.
